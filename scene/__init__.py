"""The physical model of a tracking scene: cameras, stereo rig, exposure timing, marker tools,
motion and sensor, as frozen validated dataclasses with a TOML form.

Units: mm, s, rad. Cameras follow the OpenCV convention; camera 1 is the world frame.
"""

from .validation import ScenarioError, TracksynthError
from .camera import Camera
from .motion import MOTIONS, Keyframes, Linear, Pivot, Static
from .pose import Pose, apply, quat_wxyz
from .rig import RIG_PRESETS, StereoRig, preset
from .scenario import PROFILES, RenderSettings, Scenario, StereoTiming, Stray, ToolInstance, default_scenario
from .resolve import BUILTIN_SCENARIOS, apply_overrides, builtin_names, builtin_scenario, load_scenario
from .sensor import SENSOR_PRESETS, Sensor, sensor_preset
from .timing import ExposureTiming
from .tools import BUILTIN_TOOLS, MarkerTool, ToolBody, builtin_tool

__all__ = [
    "ScenarioError", "TracksynthError", "Camera", "StereoRig", "preset", "RIG_PRESETS", "ExposureTiming", "Sensor", "SENSOR_PRESETS", "sensor_preset",
    "MarkerTool", "ToolBody", "BUILTIN_TOOLS", "builtin_tool", "Pose", "apply", "quat_wxyz",
    "Static", "Linear", "Pivot", "Keyframes", "MOTIONS", "RenderSettings", "StereoTiming",
    "ToolInstance", "Stray", "Scenario", "default_scenario", "PROFILES",
    "load_scenario", "apply_overrides", "builtin_scenario", "builtin_names", "BUILTIN_SCENARIOS",
]
