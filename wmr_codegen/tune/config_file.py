"""A controller configuration written as a controller TOML that load_config reads back to the same value."""
from __future__ import annotations

from wmr_codegen.controller.config import _RELATIVE, _SECTIONS, ControllerConfig


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, int):
        return str(v)
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return repr(float(v))


def config_toml(cfg: ControllerConfig, header: list[str]) -> str:
    """The TOML text of cfg: every field in its section, a normalized key (`X_rel`) in place of its
    absolute field where cfg has one; `header` lines become comments at the top."""
    rel = dict(cfg.relative)
    replaced = {k.removesuffix("_rel") for k in rel}
    replaced |= {"v_max"} if "v_max_rel" in rel else set()
    lines = [f"# {h}" if h else "#" for h in header]
    lines += [f"law = {_value(cfg.law)}"]
    for section, keys in (*_SECTIONS.items(), ("scales", ())):
        body = [f"{k} = {_value(getattr(cfg, k))}" for k in keys if k not in replaced]
        body += [f"{k} = {_value(rel[k])}" for k in _RELATIVE.get(section, ()) if k in rel]
        if body:
            lines += ["", f"[{section}]", *body]
    return "\n".join(lines) + "\n"
