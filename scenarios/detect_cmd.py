"""`tracksynth detect DIR`: blobs in every image of an image set -> ``DIR/detections.csv``.

Works on any folder that :class:`tracksynth.render.imageset.ImageSet` opens: ``calibration.yaml``
plus grayscale images in ``cam0/`` and ``cam1/`` (listed in ``frames.csv`` or paired by name), so
a user's own recordings go through it the same way as tracksynth's sets.

Writes, each under a temporary name renamed into place only when complete:

- ``DIR/detections.csv``: frame, camera, blob, u_px, v_px, area_px, peak, flags (OpenCV pixel
  convention; ``flags`` the :class:`tracksynth.detect.BlobFlag` bits);
- ``DIR/detections_status.csv``: frame, camera, image, status (``ok``, ``missing``, ``error``),
  blobs, dark_level_dn, level_dn, message: one row per expected image, so one unreadable or
  other-size image is recorded, not fatal; its ``image`` column is the record of which files were
  paired as one frame, and an image that only one camera has is reported by its name;
- ``DIR/detections.json``: the detector parameters used, the versions, the counts, and how the
  images were paired (``frames.csv``, the frame number in the file names, or equal file names;
  never by position).

One process at a time writes DIR: a second ``detect`` (or a ``track``, ``evaluate`` or render
into it) is refused with exit code 2, naming the process that holds it.

The run stops with one line (exit code 2) only when it cannot go on at all: no such folder, no or
bad calibration, an existing ``detections.csv`` without ``--overwrite``, or no readable image.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import time
from pathlib import Path

from tracksynth.scene import TracksynthError

COLUMNS = ("frame", "camera", "blob", "u_px", "v_px", "area_px", "peak", "flags")
STATUS_COLUMNS = ("frame", "camera", "image", "status", "blobs", "dark_level_dn", "level_dn", "message")

EPILOG = """examples:
  tracksynth detect out/default                          # defaults: relative level 0.25, weighted centroid
  tracksynth detect out/default --bias-correction --overwrite
  tracksynth detect my_recording --threshold 40 --threshold-mode dn --border flag --centroider ellipse

DIR needs calibration.yaml (cv2.FileStorage: image_width, image_height, K1, D1, K2, D2, R, T) and
grayscale images in DIR/cam0/ and DIR/cam1/ (8 or 16 bit; listed in frames.csv, or paired by
the frame number in the file names, else by equal names). Output: DIR/detections.csv, DIR/detections_status.csv, DIR/detections.json.
"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    from tracksynth.detect import BORDER_POLICIES, CENTROIDERS, THRESHOLD_MODES, DetectorParams

    d0 = DetectorParams()
    p = subparsers.add_parser(
        "detect", help="find marker blobs in an image set -> DIR/detections.csv",
        description="Threshold, label and centroid the marker blobs of every image in DIR.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dir", metavar="DIR", help="image set folder (calibration.yaml, cam0/, cam1/)")
    g = p.add_argument_group("detector")
    g.add_argument("--threshold", type=float, default=d0.threshold,
                   help="segmentation level: a fraction of the frame's peak above the dark level "
                        "(relative, default %(default)s) or DN (with --threshold-mode dn)")
    g.add_argument("--threshold-mode", choices=THRESHOLD_MODES, default=d0.threshold_mode)
    g.add_argument("--dark-level", type=float, default=None, metavar="DN",
                   help="dark level to subtract (default: estimated per image)")
    g.add_argument("--min-area", type=int, default=d0.min_area_px, metavar="PX")
    g.add_argument("--max-area", type=int, default=d0.max_area_px, metavar="PX")
    g.add_argument("--min-circularity", type=float, default=d0.min_circularity,
                   help="minimum minor/major axis ratio of the moment ellipse (default %(default)s)")
    g.add_argument("--min-peak", type=float, default=d0.min_peak_dn, metavar="DN")
    g.add_argument("--border", choices=BORDER_POLICIES, default=d0.border,
                   help="blobs touching the image border: drop them or keep them flagged (default %(default)s)")
    g.add_argument("--centroider", choices=CENTROIDERS, default=d0.centroider)
    g.add_argument("--merged-axis-ratio", type=float, default=d0.merged_axis_ratio,
                   help="flag MERGED below this whitened axis ratio (default %(default)s)")
    g.add_argument("--bias-correction", action="store_true",
                   help="move centroids to the projected sphere centres (uses the calibration)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing DIR/detections.csv")
    p.set_defaults(func=detect_command)
    return p


def params_from_args(args):
    from tracksynth.detect import DetectorParams

    return DetectorParams(threshold=args.threshold, threshold_mode=args.threshold_mode,
                          dark_level_dn=args.dark_level, min_area_px=args.min_area, max_area_px=args.max_area,
                          min_circularity=args.min_circularity, min_peak_dn=args.min_peak, border=args.border,
                          centroider=args.centroider, merged_axis_ratio=args.merged_axis_ratio,
                          bias_correction=args.bias_correction)


def _num(v) -> str:
    return repr(float(v))  # shortest round-trip text


def detect_command(args) -> str:
    from tracksynth.render.imageset import ImageSet, OutputFiles

    params = params_from_args(args)  # bad values: DetectError, one line, exit 2
    root = Path(args.dir)
    out = root / "detections.csv"
    if out.exists() and not args.overwrite:
        raise TracksynthError(f"{out} exists; use --overwrite to replace it")
    iset = ImageSet.open(root)
    # one writer per folder (a second detect, a track or a render into it is refused), held to the end
    with OutputFiles(root, guarded=("detections.csv",), overwrite=args.overwrite) as files:
        return _detect(args, params, root, out, iset, files)


def _detect(args, params, root, out, iset, files) -> str:
    from tracksynth.detect import detect_blobs
    from tracksynth.render.imageset import load_image, package_versions

    cams = iset.rig.cameras()
    width, height = cams[0].width_px, cams[0].height_px

    rows, status = [], []
    counts = {"ok": 0, "missing": 0, "error": 0}
    first_problem = None
    t0 = time.perf_counter()
    for frame in iset.frames:
        for camera in (0, 1):
            entry = iset.entry(frame, camera)
            rel = "" if entry is None else _rel(entry.image, root)
            if entry is None or not Path(entry.image).is_file():
                msg = _missing(iset, root, frame, camera) if entry is None else f"{rel}: file not found"
                status.append((frame, camera, rel, "missing", 0, "", "", msg))
                counts["missing"] += 1
                first_problem = first_problem or msg
                continue
            try:
                img = load_image(entry.image, width, height)
                blobs = detect_blobs(img, params, camera=cams[camera])
            except TracksynthError as exc:  # unreadable, other size, wrong pixel type
                msg = str(exc).replace("\n", " ")
                status.append((frame, camera, rel, "error", 0, "", "", msg))
                counts["error"] += 1
                first_problem = first_problem or msg
                continue
            for k in range(len(blobs)):
                rows.append((frame, camera, k, _num(blobs.u_px[k]), _num(blobs.v_px[k]), int(blobs.area_px[k]),
                             _num(blobs.peak[k]), int(blobs.flags[k])))
            status.append((frame, camera, rel, "ok", len(blobs), _num(blobs.dark_level_dn), _num(blobs.level_dn), ""))
            counts["ok"] += 1
    seconds = time.perf_counter() - t0
    if counts["ok"] == 0:
        raise TracksynthError(f"{root}: no image could be read ({first_problem})")

    meta = {"params": {k: getattr(params, k) for k in params.field_names()}, "images": counts,
            "blobs": len(rows), "pairing": iset.pairing, "versions": package_versions()}
    files.write("detections_status.csv", _csv(STATUS_COLUMNS, status))
    files.write("detections.json", (json.dumps(meta, indent=2) + "\n").encode())
    files.write("detections.csv", _csv(COLUMNS, rows))  # last: its presence means the run completed

    n_img = counts["ok"]
    lines = [f"wrote {len(rows)} blobs from {n_img} images ({len(iset.frames)} frames) to {out}",
             f"  {len(rows) / n_img:.1f} blobs per image; {n_img / seconds:.0f} images/s (reading included)"]
    if counts["missing"] or counts["error"]:
        lines.append(f"  {counts['missing']} missing, {counts['error']} unreadable images "
                     f"(see {root / 'detections_status.csv'}); first: {first_problem}")
    return "\n".join(lines)


def _missing(iset, root: Path, frame: int, camera: int) -> str:
    other = iset.entry(frame, 1 - camera)
    if other is None:
        return f"no image for frame {frame} camera {camera}"
    return (f"cam{camera}/ has no image of frame {frame}: only {_rel(other.image, root)} "
            f"(paired by {iset.pairing})")


def _rel(path, root: Path) -> str:
    try:
        return str(Path(path).relative_to(root))
    except ValueError:
        return str(path)


def _csv(columns, rows) -> bytes:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    w.writerows(rows)
    return buf.getvalue().encode()
