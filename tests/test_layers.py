"""The layer map of the README, enforced on the imports of every module (top level and inside
functions), and the drivers' settings mapped from the config field for field."""

from __future__ import annotations

import ast
import dataclasses
import sys
from pathlib import Path

import pytest

import agv_runtime

PACKAGE = Path(agv_runtime.__file__).resolve().parent

# Layer of a module: the longest matching entry (a package name covers its submodules).
LAYERS: dict[str, str] = {
    "agv_runtime": "values",
    "agv_runtime.types": "values",
    "agv_runtime.wheels": "values",
    "agv_runtime.json_wire": "values",
    "agv_runtime.shipped": "values",
    "agv_runtime.textfile": "values",
    "agv_runtime.config": "config",
    "agv_runtime.planning": "core",
    "agv_runtime.perception": "core",
    "agv_runtime.localization": "core",
    "agv_runtime.control": "core",
    "agv_runtime.runtime.core": "core",
    "agv_runtime.runtime.goal_motion": "core",
    "agv_runtime.runtime.tick_record": "core",
    "agv_runtime.drivers": "drivers",
    "agv_runtime.runtime": "shell",
    "agv_runtime.recorder": "shell",
    "agv_runtime.telemetry": "shell",
    "agv_runtime.fleet": "shell",
    "agv_runtime.cli": "shell",
    "agv_runtime.__main__": "shell",
    "agv_runtime.devtools": "devtools",
}

# What each layer may import (of agv_runtime).
MAY_IMPORT: dict[str, set[str]] = {
    "values": {"values"},
    "config": {"values", "config"},
    "core": {"values", "config", "core"},
    "drivers": {"values", "drivers"},
    "shell": {"values", "config", "core", "drivers", "shell"},
    "devtools": {"values", "config", "core", "drivers", "shell", "devtools"},
}

# Third-party packages a layer may use (the standard library is always allowed, except below).
THIRD_PARTY: dict[str, set[str] | None] = {
    "values": {"numpy", "orjson"},
    "config": {"yaml", "numpy"},  # numpy: the safety field polygons are checked when a config loads
    "core": {"numpy", "scipy", "numba", "yaml", "PIL"},
    "drivers": {"can", "canopen", "numpy"},
    "shell": None,  # anything the project depends on
    "devtools": None,
}
# The deterministic core does no I/O of its own: no event loop, sockets or processes.
CORE_FORBIDDEN_STDLIB = {"asyncio", "socket", "selectors", "subprocess", "signal", "ssl", "concurrent"}


def layer_of(module: str) -> str:
    best = max((name for name in LAYERS if module == name or module.startswith(name + ".")), key=len, default=None)
    assert best is not None, f"{module} is in no layer of the map (add it to LAYERS and the README)"
    return LAYERS[best]


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_module(name: str) -> bool:
    rel = Path(*name.split("."))
    return (PACKAGE.parent / rel).with_suffix(".py").is_file() or (PACKAGE.parent / rel / "__init__.py").is_file()


def imports_in(source: str, mod: str, is_package: bool = False) -> list[tuple[int, str]]:
    """(line, imported module) for every import statement anywhere in ``source`` (module
    ``mod``), inside functions too; ``from pkg import name`` counts as ``pkg.name`` when that is
    a module, else as ``pkg``; relative imports are resolved."""
    package = mod if is_package else mod.rpartition(".")[0]
    out: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out.extend((node.lineno, a.name) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                target = ".".join(parts[: len(parts) - (node.level - 1)] + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for a in node.names:
                sub = f"{target}.{a.name}"
                out.append((node.lineno, sub if target.startswith("agv_runtime") and _is_module(sub) else target))
    return out


def violations(source: str, mod: str, is_package: bool = False, where: str = "") -> list[str]:
    layer = layer_of(mod)
    where = where or mod
    bad = []
    for line, target in imports_in(source, mod, is_package):
        if target.startswith("agv_runtime"):
            if layer_of(target) not in MAY_IMPORT[layer]:
                bad.append(f"{where}:{line}: {layer} imports {target} ({layer_of(target)})")
            continue
        top = target.split(".")[0]
        if top == "__future__":
            continue
        if top in sys.stdlib_module_names:
            if layer == "core" and top in CORE_FORBIDDEN_STDLIB:
                bad.append(f"{where}:{line}: the core imports {top}")
            continue
        allowed = THIRD_PARTY[layer]
        if allowed is not None and top not in allowed:
            bad.append(f"{where}:{line}: {layer} imports third-party {top}")
    return bad


MODULES = sorted(PACKAGE.rglob("*.py"))


def test_every_module_is_in_a_layer():
    assert len(MODULES) > 100
    for path in MODULES:
        layer_of(module_name(path))


def test_imports_follow_the_layer_map():
    bad = []
    for path in MODULES:
        bad += violations(path.read_text(), module_name(path), path.name == "__init__.py",
                          str(path.relative_to(PACKAGE.parent)))
    assert not bad, "layer map violations:\n" + "\n".join(bad)


def test_the_checker_catches_a_late_import_a_relative_one_and_a_foreign_library():
    late = "import can\n\ndef f():\n    from agv_runtime.config import load_config\n    return load_config\n"
    assert violations(late, "agv_runtime.drivers.cia402.probe") == [
        "agv_runtime.drivers.cia402.probe:4: drivers imports agv_runtime.config (config)"]
    relative = "from ...runtime.core import RuntimeCore\nfrom . import codec\n"
    assert violations(relative, "agv_runtime.drivers.cia402.probe") == [
        "agv_runtime.drivers.cia402.probe:1: drivers imports agv_runtime.runtime.core (core)"]
    assert violations("import zenoh\n", "agv_runtime.drivers.lms111.probe") == [
        "agv_runtime.drivers.lms111.probe:1: drivers imports third-party zenoh"]
    assert violations("import asyncio\n", "agv_runtime.planning.probe") == [
        "agv_runtime.planning.probe:1: the core imports asyncio"]
    # The shell may use the core and the drivers; the core may not use the shell.
    assert violations("from agv_runtime.runtime.app import RuntimeApp\n", "agv_runtime.cli.probe") == []
    assert violations("from agv_runtime.recorder import McapRecorder\n", "agv_runtime.control.probe") != []


def test_readme_layer_map_names_every_layer():
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = readme.split("### Layer map", 1)[1].split("\n## ", 1)[0]
    for name in LAYERS:
        if name != "agv_runtime":
            assert f"`{name}`" in section or f"`{name}/" in section or f"`{name}." in section, name


@pytest.mark.parametrize("section,settings,override", [
    ("lidar", "agv_runtime.drivers.lms111.settings:Lms111Settings", "lidar.port=2112"),
    ("can", "agv_runtime.drivers.cia402.settings:BusSettings", "can.bitrate=250000"),
    ("drives", "agv_runtime.drivers.cia402.settings:DriveSettings", "drives.heartbeat_ms=200"),
])
def test_driver_settings_come_from_the_config_field_for_field(section, settings, override):
    import importlib

    from agv_runtime.config import load_config
    from agv_runtime.runtime.device_settings import settings_from

    mod, _, cls_name = settings.partition(":")
    cls = getattr(importlib.import_module(mod), cls_name)
    cfg = load_config(None, [])
    sec = getattr(cfg, section)
    config_fields = {f.name for f in dataclasses.fields(sec)}
    missing = [f.name for f in dataclasses.fields(cls) if f.name not in config_fields]
    assert not missing, f"{cls_name} fields without a {section}.* key: {missing}"
    built = settings_from(sec, cls)
    for f in dataclasses.fields(cls):
        assert getattr(built, f.name) == getattr(sec, f.name)
    # And a non-default value travels too.
    key, _, value = override.partition("=")
    changed = settings_from(getattr(load_config(None, [override]), section), cls)
    assert getattr(changed, key.split(".")[1]) == int(value) and changed != built
