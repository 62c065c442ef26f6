"""`agv config list | path [NAME] | show NAME|FILE [--set KEY=VALUE ...] | reference [--update FILE]`:
the shipped files, the effective config and the config reference.

* ``list``: every file shipped with the package (configs, maps, scenarios, Zenoh examples, the
  systemd unit), relative to the data folder, one per line.
* ``path [NAME]``: the absolute path of a shipped file or folder (``robot.yaml``,
  ``maps/warehouse.yaml``, ``zenoh``; ``.yaml`` may be left off); without NAME the data folder.
* ``show NAME|FILE``: the merged, validated config (the file + ``--set``, every key, defaults
  filled in) as YAML, path keys made absolute, so the output can be copied to e.g.
  /etc/agv/robot.yaml and loads back to the same config.
* ``reference``: every config key (default, valid values, meaning) as the README's Markdown
  tables, generated from the fields' ``spec(doc=...)`` (:mod:`agv_runtime.config.reference`);
  ``--update FILE`` rewrites the generated blocks of FILE (the README) in place instead.

An unknown name, an unreadable or binary file or a bad key: one line, exit code 2.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import yaml

from agv_runtime.cli import CliError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    sub.add_parser("list", help="every shipped file, relative to the data folder",
                   description="every shipped file, relative to the data folder")
    p = sub.add_parser("path", help="absolute path of a shipped file or folder (default: the data folder)",
                       description="absolute path of a shipped file or folder (default: the data folder)")
    p.add_argument("name", nargs="?", metavar="NAME", help="e.g. robot.yaml, maps/warehouse.yaml, zenoh")
    s = sub.add_parser("show", help="the merged, validated config as YAML (every key, absolute paths)",
                       description="the merged, validated config as YAML (every key, absolute paths)")
    s.add_argument("source", metavar="NAME|FILE", help="a shipped config (robot.yaml, sim.yaml) or a YAML file")
    s.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config key; the value is parsed as YAML (repeatable)")
    r = sub.add_parser("reference", help="every config key as the README's Markdown tables (from spec(doc=...))",
                       description="every config key as the README's Markdown tables (from spec(doc=...))")
    r.add_argument("--update", metavar="FILE",
                   help="rewrite the generated blocks of FILE (e.g. README.md) instead of printing")


def shipped_path(name: str) -> Path:
    """The shipped file or folder ``name`` (``.yaml`` optional); CliError if there is none."""
    from agv_runtime.shipped import data_dir

    root = data_dir()
    rel = Path(name)
    if rel.is_absolute() or ".." in rel.parts:
        raise CliError(f"{name!r} is not a shipped name (relative to the data folder; `agv config list` shows them)")
    for candidate in (root / rel, root / f"{name}.yaml"):
        if candidate.exists():
            return candidate
    raise CliError(f"no shipped file {name!r} (`agv config list` shows them)")


def run(args: argparse.Namespace) -> int:
    from agv_runtime.shipped import data_dir, listing

    if args.action == "list":
        for name in listing():
            print(name)
    elif args.action == "path":
        print(data_dir() if args.name is None else shipped_path(args.name))
    elif args.action == "reference":
        return reference(args.update)
    else:
        print(show(_source(args.source), args.overrides), end="")
    return 0


def reference(update: str | None) -> int:
    """Print the config reference, or rewrite the generated blocks of file ``update``."""
    from agv_runtime.config import reference as ref
    from agv_runtime.textfile import TextFileError, read_text

    if update is None:
        print(ref.markdown(), end="")
        return 0
    try:
        text = read_text(update, "file")
    except TextFileError as exc:
        raise CliError(f"{update}: {exc}") from None
    try:
        new = ref.update(text)
    except ValueError as exc:
        raise CliError(f"{update}: {exc}") from None
    changed = ref.differences(text)
    if new != text:
        try:
            Path(update).write_text(new)
        except OSError as exc:
            raise CliError(f"{update}: cannot write: {exc.strerror or exc}") from None
    print(f"{update}: {len(changed)} block(s) updated" + (f" ({', '.join(changed)})" if changed else ""))
    return 0


def _source(text: str) -> Path:
    path = Path(text)
    if path.is_file():
        return path
    if path.exists():
        raise CliError(f"{text}: not a file")
    return shipped_path(text)


def show(path: Path, overrides: list[str]) -> str:
    """The YAML text ``agv config show`` prints for config file ``path`` + ``overrides``."""
    from agv_runtime.config import load_config, with_absolute_paths
    from agv_runtime.runtime.run_metadata import config_to_raw

    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CliError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CliError(f"{path}: not a YAML text file (byte {exc.start} is not UTF-8)") from None
    cfg = with_absolute_paths(load_config(path, overrides))  # ConfigError: one line, exit 2
    sets = "".join(f" --set {o}" for o in overrides)
    head = (f"# agv config show {path.resolve()}{sets}\n"
            f"# every key of the merged, validated config; relative paths resolved against {cfg.base_dir}\n")
    return head + yaml.dump(config_to_raw(cfg), Dumper=_Dumper, sort_keys=False, default_flow_style=False, width=100)


class _Dumper(yaml.SafeDumper):
    """Block mappings (one key a line, as in the shipped files), lists inline: ``[2.0, 8.0, 0.0]``."""


_Dumper.add_representer(list, lambda d, v: d.represent_sequence("tag:yaml.org,2002:seq", v, flow_style=True))
