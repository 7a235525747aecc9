"""The README's first two lines are the commands a new user runs; CI must run the second."""
from tests.conftest import ROOT


def test_ci_runs_the_readme_test_command():
    lines = (ROOT / "README.md").read_text().splitlines()
    main_cmd, test_cmd = lines[0].strip(), lines[1].strip()
    assert "cpf run scenarios/paper-fig5.toml" in main_cmd and "pip install" in main_cmd
    assert "pytest" in test_cmd and "pip install" in test_cmd
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert test_cmd in [line.strip() for line in ci]
