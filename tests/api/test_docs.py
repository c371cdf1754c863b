"""docs/api.md's examples run: every ```python block, in order, in one namespace, in a temporary
folder (what a reader pastes into one session)."""
import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[2] / "docs" / "api.md"


def blocks():
    return re.findall(r"^```python\n(.*?)^```$", DOC.read_text(), flags=re.S | re.M)


def test_the_doc_has_examples_of_each_section():
    text = "\n".join(blocks())
    for name in ("run_experiment", "RunAborted", "UsageError", "open_daq", "load_rig", "load_gains", "sweep"):
        assert f"maglev.{name}" in text, name


def test_every_python_block_of_the_doc_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": "docs_api"}
    for i, code in enumerate(blocks()):
        exec(compile(code, f"{DOC}:block{i}", "exec"), namespace)
