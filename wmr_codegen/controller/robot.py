"""The controller configuration on one robot: normalized keys resolved with its M, r and ratings.

controller/scales.py says what each normalized key means; this module picks the robot's scales
(the model's M of (5) and r, the ratings of wmr_codegen.ratings) and returns the absolute
configuration that the laws and the C export use. An absolute configuration (every file written
before the normalized keys) means what it meant; only the old plant key motor_top_speed still sets
its wheel-speed bound, as it did (0.9 x motor_top_speed).
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping

from wmr_codegen.controller.config import ControllerConfig, validate
from wmr_codegen.controller.scales import RobotScales, absolute_values, robot_scales
from wmr_codegen.ratings import LEGACY_SPEED_MARGIN, Ratings
from wmr_codegen.unmodeled import derived_v_max


def scales_of(cfg: ControllerConfig, model, ratings: Ratings | None = None,
              unmodeled: Mapping[str, float] | None = None) -> RobotScales:
    """Omega, T, r and M1 of `model` with its ratings (or these), as cfg's normalized keys read them."""
    rel = dict(cfg.relative)
    ratings = model.ratings if ratings is None else ratings
    if unmodeled is not None:  # a plant table's own motor_top_speed, for a table without ratings
        ratings = dataclasses.replace(ratings, motor_top_speed=float(unmodeled.get("motor_top_speed", 0.0)))
    share = float(rel.get("v_max_rel", LEGACY_SPEED_MARGIN))
    return robot_scales(model.M(), model.params["r"], ratings.speed_scale(share if share > 0 else LEGACY_SPEED_MARGIN),
                        ratings.torque, float(rel.get("inertia_rate", 0.0)))


def for_robot(cfg: ControllerConfig, model, ratings: Ratings | None = None,
              unmodeled: Mapping[str, float] | None = None, speed_from: tuple[str, str] | None = None) -> ControllerConfig:
    """The absolute configuration of cfg on `model` (its ratings, or these; its plant keys, or these).
    A configuration the robot's scales put out of range is refused naming the robot's key that set
    the scale (scale_source; speed_from: the (file, key) of a motor_top_speed, unmodeled.top_speed_source)."""
    from wmr_codegen.errors import InputError

    plant = model.unmodeled if unmodeled is None else unmodeled
    if not cfg.is_relative:
        return robot_config(cfg, plant)
    scales = scales_of(cfg, model, ratings, unmodeled)
    values = absolute_values(dict(cfg.relative), scales, cfg.alpha)
    resolved = dataclasses.replace(cfg, relative=(), resolved_scales=(("speed_scale", scales.top_speed), ("torque_scale", scales.torque)),
                                   **values)
    try:
        return validate(resolved, "the controller configuration on this robot")
    except InputError as exc:
        file, key = scale_source(exc.key, scales, model, ratings, speed_from)
        raise InputError(file, key, f"gives the controller a top-speed scale of {scales.top_speed:.3g} rad/s and a torque "
                         f"scale of {scales.torque:.3g} N m, with which its {exc.key} {exc.reason}") from None


def scale_source(config_key: str | None, scales: RobotScales, model, ratings: Ratings | None,
                 speed_from: tuple[str, str] | None) -> tuple[str, str]:
    """(file, key) of the robot's number that set the scale `config_key` of the configuration is
    in (controller.scales.RULES): the top speed (speed_from, a motor_top_speed, else the rated
    top_speed) for a speed, the rated torque_limit for a torque; for a gain (torque per speed) the
    one further from Table 1's (20 rad/s, 30 N m)."""
    import math
    from pathlib import Path

    from wmr_codegen.controller.scales import RULES
    from wmr_codegen.ratings import LEGACY

    manifest = str(Path(model.source) / "manifest.json")
    speed = speed_from or (manifest if ratings is None else "the robot's ratings", "ratings.top_speed")
    torque = (manifest if ratings is None else "the robot's ratings", "ratings.torque_limit")
    field = (config_key or "").split(".")[-1]
    kind = next((k for rel, (f, k) in RULES.items() if f == field), "speed")
    if kind in ("speed", "input"):
        return speed
    if kind == "torque":
        return torque
    off_speed = abs(math.log(scales.top_speed / LEGACY["top_speed"]))
    off_torque = abs(math.log(scales.torque / LEGACY["torque_limit"]))
    return speed if off_speed >= off_torque else torque


def robot_config(config, values: Mapping[str, float] | None):
    """The controller configuration with guard.v_max derived from the robot's motor_top_speed
    when the table has one; otherwise the configuration as it is (today's behaviour).

    A configuration with normalized keys is resolved on the packaged Table 1 robot with these
    plant keys (controller.robot.for_robot does it on any robot)."""
    if getattr(config, "is_relative", False):
        from wmr_codegen.model import Model

        return for_robot(config, Model.load(), unmodeled=dict(values or {}))
    top = (values or {}).get("motor_top_speed", 0.0)
    if not top:
        return config
    return config.replace(v_max=derived_v_max(top))
