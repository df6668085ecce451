"""Where the omni camera's mirror is in its image: one source, the camera's own model.

On the robot the omni image is a camera's picture of the mirror: a disc (the
mirror, centre ``cx, cy``, radius ``radius_px`` of ``[can.cameras.omni]``, measured
as docs/deploy.md says) in a square of housing, cables and whatever else is around.
Segmentation must look inside the disc only, so it reads the circle from the same
table the hal builds that camera from (:func:`hal.opencv_camera.model_from_config`,
the same defaults). A ``[vision]`` setting of its own was never set by
``deploy/robot.toml``, so on the robot segmentation ran over the whole crop.

The simulator renders the mirror image itself and leaves everything outside the disc
black: there is nothing to mask, so no circle (a mask would also cut the rim pixels
the render keeps, by half a pixel of rounding, and change what it sees).
"""

from __future__ import annotations

from controller.config import StrataConfig
from hal.camera import OmniMirrorModel
from hal.opencv_camera import model_from_config

Circle = tuple[float, float, float]


def uses_camera_tables(cfg: StrataConfig) -> bool:
    """True when the hal's cameras are the ``[can.cameras.*]`` devices: the can
    backend, unless its emulated ODrive drives the simulated robot (then the
    simulator's cameras are used, as :class:`hal.can.hardware.CanHardware` does)."""
    if cfg.hal.backend != "can":
        return False
    return not (cfg.can.emulate and cfg.can.emulate_plant == "sim")


def mirror_circles(cfg: StrataConfig) -> dict[str, Circle]:
    """Camera name -> (cx, cy, r) px of its mirror disc, for the cameras that have one
    in this run (empty: segment whole images)."""
    if not uses_camera_tables(cfg):
        return {}
    out: dict[str, Circle] = {}
    for name, table in cfg.can.cameras.items():  # an open table: each camera's own keys
        if not isinstance(table, dict) or str(table.get("source", "")).strip() == "":
            continue  # no such camera (the hal leaves it out too)
        if table.get("model", "pinhole") != "omni":
            continue
        m = model_from_config(table)
        assert isinstance(m, OmniMirrorModel)
        out[name] = (m.cx, m.cy, m.radius_px)
    return out
