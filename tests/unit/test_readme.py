"""The README's snippets are the files the suite runs, and its set-up commands are what CI runs."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_readme_embeds_the_example_test_verbatim():
    readme = (ROOT / "README.md").read_text()
    example = (ROOT / "tests" / "integration" / "test_readme_example.py").read_text()
    assert f"```python\n{example}```" in readme


def test_ci_runs_the_two_readme_commands_literally():
    readme = (ROOT / "README.md").read_text().splitlines()
    first_block = readme[readme.index("```bash") + 1 : readme.index("```bash") + 3]
    ci = (ROOT / ".ci" / "run").read_text()
    for command in first_block:
        assert command in ci, command
