"""Issue 13 §6: the README's config reference is generated from the config's own spec(doc=...)
(`agv config reference`), and a test fails when the README differs."""

from __future__ import annotations

import re
from pathlib import Path

from agv_runtime.cli import main
from agv_runtime.config import reference as ref

README = Path(__file__).resolve().parents[1] / "README.md"


def test_the_readme_config_reference_is_the_generated_one():
    text = README.read_text()
    stale = ref.differences(text)
    assert not stale, (f"README.md's config reference differs from the spec(doc=...) of the config sections in: "
                       f"{', '.join(stale)}. Regenerate it with `{ref.REGENERATE}` (from the checkout).")


def test_every_key_is_documented_and_listed_once():
    keys = list(ref.keys())
    assert len(keys) > 300
    undocumented = [k.key for k in keys if not k.doc.strip()]
    assert not undocumented, f"write a spec(doc=...) for: {', '.join(undocumented)}"
    text = ref.markdown()
    rows = re.findall(r"^\| `([\w.]+)` \|", text, flags=re.M)
    assert sorted(rows) == sorted(k.key for k in keys)
    # The README holds each key in exactly one generated row.
    readme_rows = re.findall(r"^\| `([\w.]+)` \|", "".join(ref.readme_blocks(README.read_text()).values()), flags=re.M)
    assert sorted(readme_rows) == sorted(k.key for k in keys)


def test_rows_show_default_valid_values_and_doc():
    rows = {m[0]: m[1:] for m in re.findall(r"^\| `([\w.]+)` \| (.*?) \| (.*?) \| (.*) \|$", ref.markdown(), flags=re.M)}
    assert rows["robot.radius"][:2] == ("`0.25`", "number > 0")
    assert rows["drives.left_node_id"][:2] == ("`1`", "integer >= 1, <= 127")
    assert rows["can.interface"][:2] == ("`virtual`", "`socketcan`, `slcan`, `virtual`, `remote`")
    assert rows["planner.global.risk_cutoff"][:2] == ("`null`", "number > 0 or null")
    assert rows["mission.initial_pose"][:2] == ("`[0.0, 0.0, 0.0]`", "3 numbers")
    assert rows["telemetry.zenoh.listen"][0] == '`["tcp/127.0.0.1:7447"]`'
    # A '|' in a doc (|RG| of the paper) is escaped, so the table keeps four columns.
    assert "\\|RG\\|" in rows["planner.local.goal_tolerance"][2]


def test_update_rewrites_changed_missing_and_stale_blocks_only():
    good = README.read_text()
    blocks = ref.readme_blocks(good)
    # A changed row, a deleted block and a block of a group that no longer exists.
    broken = good.replace("| `robot.v_max` | `0.5` |", "| `robot.v_max` | `0.7` |")
    broken = broken.replace(blocks["can"], "")
    broken = broken.replace(blocks["sim"], blocks["sim"] + "\n" + blocks["sim"].replace(": sim -->", ": gone -->"))
    assert set(ref.differences(broken)) == {"robot", "can", "gone"}
    fixed = ref.update(broken)
    assert ref.differences(fixed) == []
    assert ref.update(good) == good
    # The hand-written prose around the blocks is kept.
    assert "Because r counts cells" in fixed and "The shell's side of a replan" in fixed


def test_agv_config_reference_prints_and_updates(capsys, tmp_path):
    assert main(["config", "reference"]) == 0
    assert capsys.readouterr().out == ref.markdown()
    copy = tmp_path / "README.md"
    copy.write_text(README.read_text().replace("| `robot.v_max` | `0.5` |", "| `robot.v_max` | `9` |"))
    assert main(["config", "reference", "--update", str(copy)]) == 0
    assert "1 block(s) updated (robot)" in capsys.readouterr().out
    assert copy.read_text() == README.read_text()
    # A file with no markers is refused in one line (nothing to update).
    bare = tmp_path / "bare.md"
    bare.write_text("# nothing here\n")
    assert main(["config", "reference", "--update", str(bare)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no generated config reference block" in err[0]


def test_tag_like_angle_brackets_outside_code_are_entities():
    rows = {m[0]: m[1] for m in re.findall(r"^\| `([\w.]+)` \| .*? \| .*? \| (.*) \|$", ref.markdown(), flags=re.M)}
    assert "agv/&lt;robot_id>/..." in rows["telemetry.robot_id"]
    assert ref._cell("`a<b>` and <c>, x < 1, y <= 2") == "`a<b>` and &lt;c>, x < 1, y <= 2"
