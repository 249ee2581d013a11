"""CI runs the README's test command, with what that command needs installed."""

from __future__ import annotations

import re
import tomllib

from helpers import ROOT

#: the README's install-and-test line
COMMAND = re.compile(
    r'^python3 -m pip install -e "\.\[test\]" && (python3 -m pytest.*)$', re.M
)


def readme_test_command() -> str:
    match = COMMAND.search((ROOT / "README.md").read_text(encoding="utf-8"))
    assert match, "README.md has no test command"
    return match.group(1)


def test_ci_runs_the_readme_test_command():
    command = readme_test_command().replace("python3 ", "python ")
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert f'python -m pip install --quiet -e ".[test]" && {command}\n' in ci


def test_the_test_extra_has_the_plugins_the_command_uses():
    command = readme_test_command()
    with (ROOT / "pyproject.toml").open("rb") as f:
        extra = tomllib.load(f)["project"]["optional-dependencies"]["test"]
    names = {re.split(r"[<>=!~ \[]", req, maxsplit=1)[0] for req in extra}
    assert "pytest" in names
    if re.search(r"(^| )-n ", command):
        assert "pytest-xdist" in names
