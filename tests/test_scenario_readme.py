"""The docs a reader copies from: docs/fmus.md's FMU interface tables match the built FMUs
(`python build.py docs` rewrites them), the README keeps its two commands and its generated
results block, and every TOML example of docs/scenarios.md and docs/campaigns.md is a file
the checker accepts."""

from pathlib import Path

from tooling.docs import FMUS, README, interfaces_markdown, markers, update_fmu_tables

DOCS = Path(__file__).resolve().parent.parent / "docs"


def test_fmu_tables_are_up_to_date(built_fmus):
    assert not update_fmu_tables(write=False), \
        "docs/fmus.md's FMU tables differ from the built FMUs: run `python build.py docs`"


def test_tables_name_every_variable_with_unit_and_description(built_fmus):
    from cosim.instance import model_info

    text = interfaces_markdown()
    for path in built_fmus.values():
        info = model_info(path)
        for v in info.variables.values():
            if v.causality in ("input", "output", "parameter", "calculatedParameter"):
                row = next(line for line in text.splitlines() if line.startswith(f"| `{v.name}` |")
                           and v.description.replace("|", "\\|") in line)
                if v.type == "Real":
                    assert f"| {v.unit} |" in row


def test_readme_keeps_the_two_commands_and_the_generated_blocks_their_files():
    text = README.read_text()
    assert "python -m pip install -r requirements.txt && python build.py run\n" in text
    assert "python -m pip install -r requirements.txt && python -m pytest -q\n" in text
    for path, block in ((README, "paper-results"), (FMUS, "fmu-interfaces")):
        begin, end = markers(block)
        body = path.read_text()
        assert begin in body and end in body, (path, block)


def _toml_blocks(text: str) -> list[str]:
    import re
    return re.findall(r"^```toml\n(.*?)^```", text, re.S | re.M)


def test_every_toml_block_of_the_docs_is_a_file_the_checker_accepts(built_fmus, tmp_path):
    """A reader copies the examples of docs/scenarios.md (scenario files) and
    docs/campaigns.md (campaign files: they name their base ``scenario``): both
    checking stages must accept each as written."""
    import tomllib

    from campaigns import load_campaign, plan
    from study.runner import prepare
    from study.scenario import load_scenario

    for doc, kind in (("scenarios.md", "scenario"), ("campaigns.md", "campaign")):
        blocks = _toml_blocks((DOCS / doc).read_text())
        assert blocks, f"docs/{doc} shows no TOML"
        for block in blocks:
            table = tomllib.loads(block)
            assert ("scenario" in table) == (kind == "campaign"), (doc, table["name"])
            path = tmp_path / f"{table['name']}.toml"
            path.write_text(block)
            if kind == "campaign":
                campaign = load_campaign(path)
                plan(campaign, prepare(campaign.scenario).infos)   # raises ScenarioError naming the key
            else:
                prepare(load_scenario(path))   # raises ScenarioError naming the key


def test_the_toml_block_finder_finds_a_refused_block(tmp_path):
    """The test above reads real blocks: one with step_time under a square wave is found and refused."""
    import pytest

    from study.scenario import ScenarioError, load_scenario

    doc = ("x\n```toml\nname = \"bad\"\ndescription = \"d\"\nstop_time = 1.0\n"
           "output_interval = 0.1\n[altitude_command]\nshape = \"square\"\nstep_time = 1.0\n```\n")
    (block,) = _toml_blocks(doc)
    (tmp_path / "bad.toml").write_text(block)
    with pytest.raises(ScenarioError, match="does not apply to shape 'square'"):
        load_scenario(tmp_path / "bad.toml")
