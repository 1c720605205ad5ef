"""The README starts with the two commands, and CI runs exactly its test command."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _readme_commands():
    text = (ROOT / "README.md").read_text()
    block = text.split("```bash", 1)[1].split("```", 1)[0]
    return [ln.strip() for ln in block.strip().splitlines() if ln.strip()]


def test_readme_starts_with_two_commands():
    text = (ROOT / "README.md").read_text()
    assert text.lstrip().startswith("# l1hsv")
    cmds = _readme_commands()
    assert len(cmds) == 2
    assert "pip install" in cmds[0] and "pip install" in cmds[1]
    assert "pytest" in cmds[1]


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text()
    assert _readme_commands()[1] in ci.splitlines()


def test_readme_python_example_runs():
    import matplotlib

    matplotlib.use("Agg")
    text = (ROOT / "README.md").read_text()
    block = text.split("```python", 1)[1].split("```", 1)[0]
    namespace: dict = {}
    exec(compile(block, "README.md", "exec"), namespace)
    assert namespace["result"].status == "ok"
    assert namespace["lin"].states[-1] == "xi2_dot"
    assert namespace["sys"].nstates == 11
    assert [str(r.status) for r in namespace["results"]] == ["stiff", "diverged", "ok"]
