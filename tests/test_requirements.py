"""`require(part)` itself: a missing outside part skips its test with the part named first, and
under CI fails it instead (the guarantee every test that needs DUNE, Chromium, PostgreSQL, the
contract's checker or the console's tools leans on). Broken once (`in_ci` always False): the CI
cases failed."""

from __future__ import annotations

from pathlib import Path

import pytest
import requirements
from requirements import PARTS, in_ci, require


def _missing_checker(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setattr(requirements, "CONTRACT", tmp_path / "no-contract-here")


@pytest.mark.parametrize("value", ["true", "1", "yes", "TRUE"])
def test_a_missing_part_fails_under_ci_naming_it(monkeypatch, tmp_path, value) -> None:
    _missing_checker(monkeypatch, tmp_path)
    monkeypatch.setenv("CI", value)
    assert in_ci()
    with pytest.raises(pytest.fail.Exception) as e:
        require("checker")
    assert "required part missing under CI: checker:" in str(e.value) and "no-contract-here" in str(e.value)


@pytest.mark.parametrize("value", [None, "", "0", "false", "no"])
def test_a_missing_part_skips_outside_ci_with_the_part_first(monkeypatch, tmp_path, value) -> None:
    _missing_checker(monkeypatch, tmp_path)
    if value is None:
        monkeypatch.delenv("CI", raising=False)
    else:
        monkeypatch.setenv("CI", value)
    assert not in_ci()
    with pytest.raises(pytest.skip.Exception) as e:
        require("checker")
    # the summary (conftest.pytest_terminal_summary) groups skips by this prefix
    part, _, why = str(e.value).partition(": ")
    assert part == "checker" and part in PARTS and "no-contract-here" in why


def test_a_part_that_is_there_lets_the_test_run_and_an_unknown_one_is_an_error(monkeypatch, tmp_path) -> None:
    (tmp_path / "check_plan.py").write_text("# the contract's checker\n")
    monkeypatch.setattr(requirements, "CONTRACT", tmp_path)
    monkeypatch.setenv("CI", "true")
    assert require("checker") is None
    with pytest.raises(ValueError):
        require("docker")
