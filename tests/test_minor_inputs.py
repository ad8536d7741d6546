"""The small things a user hits: each is one clear line or works as expected."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from telehaptic_mj.cli import main
from telehaptic_mj.world import authoring
from telehaptic_mj.world.curve_files import builtin_curve, load_curve


def test_a_curve_file_with_a_byte_order_mark_loads(tmp_path: Path) -> None:
    sine = builtin_curve("sine_spheres")
    bom = tmp_path / "bom.json"
    bom.write_bytes(b"\xef\xbb\xbf" + Path(sine.source).read_bytes())
    np.testing.assert_array_equal(load_curve(bom).centres, sine.centres)


def test_a_semicolon_csv_gets_the_hint(tmp_path: Path, capsys) -> None:
    csv = tmp_path / "semi.csv"
    csv.write_text("x;y\n1;2\n2;3\n3;4\n4;5\n")
    assert main(["curve", "--csv", str(csv), "--out", str(tmp_path / "s.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "separated by ';'" in err and "commas" in err


def test_extra_csv_columns_are_named_in_a_warning(tmp_path: Path, capsys) -> None:
    csv = tmp_path / "three.csv"
    csv.write_text("x,y,label\n1,2,a\n2,3,b\n3,4,c\n4,5,d\n")
    assert main(["curve", "--csv", str(csv), "--out", str(tmp_path / "t.json")]) == 0
    err = capsys.readouterr().err
    assert "1 more ignored" in err and "'label'" in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("where", ["first", "last"])
def test_debug_works_anywhere_on_the_line(tmp_path: Path, monkeypatch, where: str) -> None:
    calls = []

    def broken(*args, **kwargs):
        calls.append(args)
        raise RuntimeError("a bug")

    monkeypatch.setattr(authoring, "sample_function", broken)
    argv = ["curve", "--expr", "x", "--out", str(tmp_path / "c.json")]
    argv = ["--debug", *argv] if where == "first" else [*argv, "--debug"]
    with pytest.raises(RuntimeError, match="a bug"):
        main(argv)
    assert calls
    assert main(argv[:-1] if where == "last" else argv[1:]) == 1  # without it: one line


def test_bench_batch_zero_names_the_option(capsys) -> None:
    assert main(["bench", "--batch", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("argument --batch: batch size must be >= 1, got 0")


def test_a_truncated_recording_is_one_line_without_rerun_warnings(tmp_path: Path,
                                                                  capfd) -> None:
    rrd = tmp_path / "ok.rrd"
    assert main(["run", "--case", "3", "--duration", "0.05", "--no-probe", "--quiet",
                 "--rrd", str(rrd)]) == 0
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(rrd.read_bytes()[:2000])
    capfd.readouterr()
    assert main(["view", str(cut), "--web"]) == 2
    err = capfd.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "not a recording" in err and "legacy" not in err


def test_a_dangling_json_link_creates_no_folders(tmp_path: Path, capsys) -> None:
    link = tmp_path / "out.json"
    link.symlink_to(tmp_path / "nope" / "deeper" / "x.json")
    assert main(["run", "--case", "1", "--duration", "0.05", "--quiet", "--json",
                 str(link)]) == 2
    assert not (tmp_path / "nope").exists()
    assert "whose folder does not exist" in capsys.readouterr().err
