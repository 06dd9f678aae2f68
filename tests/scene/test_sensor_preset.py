"""The `ir-tracker` sensor preset: how a scenario names it, and that its values agree with the
physics and the published figures docs/sensor.md derives them from."""

import math

import numpy as np
import pytest

from tracksynth.scene import SENSOR_PRESETS, Scenario, ScenarioError, Sensor, load_scenario, sensor_preset

IR = SENSOR_PRESETS["ir-tracker"]
#: docs/sensor.md: 850 nm illumination, f/2.8, 4.8 um pixels (onsemi PYTHON 1300 datasheet)
WAVELENGTH_UM, F_NUMBER, PITCH_UM = 0.85, 2.8, 4.8


def test_a_scenario_names_the_preset_and_may_change_its_fields():
    s = Scenario.from_toml('[sensor]\npreset = "ir-tracker"\n')
    assert s.sensor == sensor_preset("ir-tracker") == Sensor(**IR)
    s = Scenario.from_toml('[sensor]\npreset = "ir-tracker"\nread_noise_e = 5.0\n')
    assert s.sensor.read_noise_e == 5.0 and s.sensor.bit_depth == 10 and s.sensor.psf_sigma_px == IR["psf_sigma_px"]


def test_the_resolved_scenario_has_the_values_and_reads_back_equal():
    s = Scenario.from_toml('[sensor]\npreset = "ir-tracker"\n')
    text = s.to_toml()
    assert "preset" not in text.split("[sensor]")[1].split("[")[0]  # resolved: the values, not the name
    assert Scenario.from_toml(text) == s


@pytest.mark.parametrize("value, shown", [('"ir"', "'ir'"), ("3", "3"), ('["ir-tracker"]', "['ir-tracker']")])
def test_an_unknown_preset_is_named(value, shown):
    with pytest.raises(ScenarioError, match=rf"^sensor.preset must be one of 'ir-tracker', got {re_escape(shown)}$"):
        Scenario.from_toml(f"[sensor]\npreset = {value}\n")


def re_escape(s):
    import re

    return re.escape(s)


def test_a_bad_change_to_the_preset_names_the_field():
    with pytest.raises(ScenarioError, match=r"^sensor.read_noise_e must be"):
        Scenario.from_toml('[sensor]\npreset = "ir-tracker"\nread_noise_e = -1.0\n')


def test_over_a_base_and_as_a_dotted_override_the_preset_replaces_the_sensor(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('base = "default"\n[sensor]\npreset = "ir-tracker"\ngain_dn_per_e = 0.09\n')
    s = load_scenario(f)
    assert s.sensor == sensor_preset("ir-tracker", gain_dn_per_e=0.09)
    assert s.tools == load_scenario("default").tools  # the rest is the base's
    assert load_scenario("default", **{"sensor.preset": "ir-tracker"}).sensor == sensor_preset("ir-tracker")


def test_psf_is_at_least_the_diffraction_core_and_under_a_pixel():
    """Airy core as a Gaussian: sigma = 0.42 lambda N (0.21 px here); charge diffusion at 850 nm
    and lens aberrations add to it in quadrature, so the preset's sigma lies above it and, for a
    lens worth its pixels, under one pixel."""
    sigma_diffraction_px = 0.42 * WAVELENGTH_UM * F_NUMBER / PITCH_UM
    assert sigma_diffraction_px == pytest.approx(0.208, abs=1e-3)
    assert sigma_diffraction_px < IR["psf_sigma_px"] < 1.0


def test_dynamic_range_adc_and_exposure_follow_the_datasheet_and_the_exposure_rule():
    s = sensor_preset("ir-tracker")
    # 10 ke- full well over 10 e- read noise: 60 dB, as the PYTHON-sensor cameras state (59 dB)
    assert 20 * math.log10(s.full_well_e / s.read_noise_e) == pytest.approx(60.0, abs=1.0)
    # the 10-bit ADC spans the full well (within 5%), and one DN is no coarser than the read noise
    assert (s.max_dn - s.dark_level_dn) / s.gain_dn_per_e == pytest.approx(s.full_well_e, rel=0.05)
    assert 1.0 / s.gain_dn_per_e <= s.read_noise_e
    # the dark level leaves the read noise unclipped (more than 9 sigma above 0 DN)
    assert s.dark_level_dn > 9 * s.gain_dn_per_e * s.read_noise_e
    # dynamic range control (NDI: the brightest marker set just below the maximum): a head-on
    # marker pixel at the default 5 ms exposure reaches 80% of the full well
    assert s.marker_flux_e_per_s * 5e-3 == pytest.approx(0.8 * s.full_well_e)


def test_its_pixels_follow_the_sensor_model():
    """Dark pixels: sigma = gain x read noise (1 DN), rounded; a head-on marker pixel at 5 ms:
    mean dark + gain x 8000 e-, variance gain^2 (8000 + read^2) + 1/12. 5 standard errors over
    200 000 pixels (the sample size)."""
    s = sensor_preset("ir-tracker", psf_sigma_px=0.0)
    n = 200_000
    e = s.electrons(np.ones((n // 500, 500), np.float32), 5e-3)
    lit = s.digitise(e, np.random.default_rng(3)).astype(float)
    dark = s.digitise(np.zeros((n // 500, 500), np.float32), np.random.default_rng(4)).astype(float)
    assert s.dtype == np.uint16
    for im, mean_e in ((lit, 8000.0), (dark, 0.0)):
        mean = s.dark_level_dn + s.gain_dn_per_e * mean_e
        var = s.gain_dn_per_e ** 2 * (mean_e + s.read_noise_e ** 2) + 1.0 / 12.0
        assert abs(im.mean() - mean) < 5 * math.sqrt(var / n)
        assert abs(im.var(ddof=1) - var) < 5 * var * math.sqrt(2.0 / (n - 1))
    assert lit.max() < s.max_dn  # no clipping at 80% of the full scale
