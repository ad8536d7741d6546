"""``telehaptic run --case``: the cases people ask for, as they ask for them."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from telehaptic_mj.cli import main


@pytest.mark.parametrize("case_args", [["--case", "2,3"], ["--case", "2", "--case", "3"],
                                       ["--case", "3", "--case", "1,2"]])
def test_listed_and_repeated_cases_all_run_in_the_order_named(
        tmp_path: Path, case_args: list[str]) -> None:
    out = tmp_path / "run.json"
    assert main(["run", *case_args, "--duration", "0.2", "--no-probe", "--json", str(out),
                 "--quiet"]) == 0
    wanted = [k for a in case_args[1::2] for k in a.split(",")]
    assert list(json.loads(out.read_text())["cases"]) == wanted


@pytest.mark.parametrize(("case_args", "why"), [
    (["--case", "2,2"], "case 2 is named twice"),
    (["--case", "3", "--case", "3"], "case 3 is named twice"),
    (["--case", "2,"], "an empty case"),
    (["--case", "2,9"], "invalid choice: '9'"),
])
def test_a_bad_case_list_is_one_line_naming_the_option(
        capsys, case_args: list[str], why: str) -> None:
    code = main(["run", *case_args, "--duration", "0.2", "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "--case" in err and why in err
