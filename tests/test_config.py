"""Options declared once: flags, help, validation, the sweep's coercion and the README table all
follow DeformConfig's declarations, and disagree with the resolved config nowhere."""
import argparse
import re
import typing
from dataclasses import fields
from pathlib import Path

import pytest

from mideform.cli import parser
from mideform.config import PRESETS, ConfigError, DeformConfig, parse_setting, resolve_config
from mideform.flags import add_config_flags, config_overrides

ROOT = Path(__file__).parents[1]
FIELDS = [f for f in fields(DeformConfig) if f.name != "preset"]


def deform_help() -> str:
    sub = next(a for a in parser()._actions if isinstance(a, argparse._SubParsersAction))
    return " ".join(sub.choices["deform"].format_help().split())  # one line: help wraps anywhere


def shown(v) -> str:
    if isinstance(v, tuple):
        return ",".join(f"{x:g}" if isinstance(x, float) else str(x) for x in v) or "none"
    return "none" if v is None else str(v).lower() if isinstance(v, bool) else str(v)


@pytest.mark.parametrize("f", FIELDS, ids=lambda f: f.name)
def test_help_gives_each_settings_real_default_and_preset_values(f):
    text = deform_help()
    flag = "--" + f.name.replace("_", "-")
    assert flag in text
    if f.name == "prompt":
        return
    default = getattr(resolve_config("cpu"), f.name)  # what a run really gets, not the declaration
    options = text[text.index("options:"):]
    at = re.search(re.escape(flag) + r"[ ,]", options).start()
    start = at + len(flag) + 1 + (len(" --no-" + f.name) if options[at + len(flag)] == "," else 0)
    nxt = re.search(r" --[a-z]", options[start:])
    help_of_flag = options[at:start + (nxt.start() if nxt else len(options))]
    assert f"default: {shown(default)}" in help_of_flag
    for preset in PRESETS:
        value = getattr(resolve_config(preset), f.name)
        if value != default:
            assert f"{preset}: {shown(value)}" in help_of_flag, (preset, help_of_flag)


def _other_value(f):
    """A valid value different from the default, and its text on the command line."""
    default = getattr(DeformConfig(), f.name)
    m = f.metadata
    if isinstance(default, tuple):  # list settings: one item
        v = (1.0,) if f.name == "prompt_weights" else ("a cube",)
        return v, ["--" + f.name.replace("_", "-") + "=" + shown(v)]
    if m["choices"]:
        v = next(c for c in m["choices"] if c != default)
    elif isinstance(default, bool):
        return (not default), ["--no-" + f.name.replace("_", "-")] if default else ["--" + f.name.replace("_", "-")]
    elif isinstance(default, int):
        v = default + 2
    elif default is None and float in typing.get_args(typing.get_type_hints(DeformConfig)[f.name]):  # float | None
        v = 0.5
    elif isinstance(default, float):
        v = min(default + 0.25, m["high"]) if m["high"] is not None and default + 0.25 > m["high"] else default + 0.25
        v = 0.5 if v == default else v
    else:
        v = ("a cube" if f.name in ("prompt", "base_prompt") else "bundled" if f.name == "encoder" else
             "1.5>1:3" if f.name == "remesh_length" else "scene.xml")
    return v, ["--" + f.name.replace("_", "-") + "=" + str(v)]  # '=': a value may start with '-' (--up=-y)


@pytest.mark.parametrize("f", FIELDS, ids=lambda f: f.name)
def test_every_setting_has_a_flag_that_sets_it(f):
    value, argv = _other_value(f)
    base = ["deform", "m.obj"] + ([] if f.name == "prompt" else ["--prompt", "x"])
    args = parser().parse_args(base + argv)
    overrides = config_overrides(args)
    assert overrides[f.name] == value
    if f.name not in ("scene", "base_image"):  # a base image needs an image prompt
        assert getattr(resolve_config(args.preset, **overrides), f.name) == value


def test_a_flag_not_given_leaves_the_presets_value():
    args = parser().parse_args(["deform", "m.obj", "--prompt", "x", "--preset", "demo", "--iters", "7"])
    cfg = resolve_config(args.preset, **config_overrides(args))
    assert cfg.iters == 7 and cfg.lr == PRESETS["demo"]["lr"] and cfg.vc is True


@pytest.mark.parametrize("name, value, message", [
    ("iters", 0, "iters=0: must be an integer >= 1"),
    ("iters", 2.5, "iters=2.5: must be an integer >= 1"),
    ("lr", 0.0, "lr=0.0: must be a finite number > 0"),
    ("alpha", float("nan"), "alpha=nan: must be a finite number >= 0"),
    ("lr_decay", 1.5, "lr_decay=1.5: must be a finite number in [0, 1]"),
    ("cameras", "close", "cameras='close': must be one of 'reference', 'framed'"),
    ("vc", "yes", "vc='yes': must be true or false"),
    ("vc_views", 1, "vc_views=1: view consistency compares views"),
    ("sppp", -1, "sppp=-1: must be an integer >= 0"),
])
def test_values_out_of_their_declared_range_are_one_line_errors(name, value, message):
    with pytest.raises(ConfigError) as info:
        resolve_config("cpu", **{name: value})
    assert str(info.value).startswith(message) and "\n" not in str(info.value)


def test_text_values_are_coerced_by_the_declared_type():
    assert parse_setting("iters", " 10 ") == 10 and parse_setting("lr", "0.01") == 0.01
    assert parse_setting("vc", "false") is False and parse_setting("vc", "yes") is True
    assert parse_setting("base_prompt", "none") is None and parse_setting("base_prompt", "a cow") == "a cow"
    assert parse_setting("elev_beta", 2) == 2  # non-text values pass through
    with pytest.raises(ConfigError, match=r"iters='many': must be an integer >= 1"):
        parse_setting("iters", "many")
    with pytest.raises(ConfigError, match="unknown setting 'iterations'"):
        parse_setting("iterations", "3")


def test_a_command_can_show_its_own_default():
    p = argparse.ArgumentParser()
    add_config_flags(p, skip=("prompt",), defaults={"encoder": "random:ViT-B-32"})
    assert p.parse_args([]).encoder == "random:ViT-B-32"
    assert "default here: random:ViT-B-32" in " ".join(p.format_help().split())


def test_the_view_elevation_default_is_the_cameras_reference():
    """config imports no renderer, so it states the reference's Beta(1, 5) itself: the same number."""
    from mideform.config import DeformConfig
    from mideform.render.cameras import REFERENCE_ELEV_BETA

    assert DeformConfig().elev_beta == REFERENCE_ELEV_BETA


def test_config_imports_no_stage_but_the_registries():
    """config reads its choices and the plug-ins' settings from the two registries, and imports no
    other stage (no renderer, no geometry, no mesh reader)."""
    import ast
    from pathlib import Path

    import mideform.config

    tree = ast.parse(Path(mideform.config.__file__).read_text())
    found = {("." * n.level) + (n.module or "") for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level}
    assert found <= {".", ".guidance.guidance", ".options", ".parameterization.parameterization", ".presets"}, found


def test_reading_the_settings_loads_no_heavy_library():
    """Importing config (as ``mideform --help`` does) reads every kind's settings without torch,
    Mitsuba, libigl or scipy."""
    import subprocess
    import sys

    code = ("import sys, mideform.config\n"
            "print(sorted(m for m in ('torch', 'mitsuba', 'drjit', 'igl', 'scipy', 'open_clip') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "[]"
