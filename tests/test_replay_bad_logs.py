"""A bad log gets one line naming the file, the row and the column, exit 2, and nothing is written."""
from __future__ import annotations

import pytest

from wmr_codegen.cli import main

GOOD = """t[s],enc_R[rad],enc_L[rad],gyro[rad/s],fix_time[s],fix_x[m],fix_y[m],fix_theta[rad]
0.0,0.0,0.0,0.1,-0.007,0.0,0.0,0.0
0.001,0.001,0.0,0.1,,,,
0.002,0.002,0.001,0.1,,,,
0.003,0.003,0.001,0.1,,,,
0.004,0.004,0.002,0.1,,,,
0.005,0.005,0.002,0.1,-0.002,0.0001,0.0,0.0
"""


def lines(text: str) -> list[str]:
    return text.splitlines()


def with_row(i: int, row: str) -> str:
    ls = lines(GOOD)
    ls[i] = row
    return "\n".join(ls) + "\n"


def with_truth(i: int, cells: str) -> str:
    """GOOD with truth columns (the origin), row i's truth cells replaced."""
    ls = [ln + ("," + ",".join(f"{c}[{u}]" for c, u in (("true_x", "m"), ("true_y", "m"), ("true_theta", "rad"))) if k == 0 else
                ("," + cells if k == i else ",0.0,0.0,0.0")) for k, ln in enumerate(lines(GOOD))]
    return "\n".join(ls) + "\n"


CASES = {
    "non-monotonic time": (with_row(3, "0.0005,0.002,0.001,0.1,,,,"), "row 4, column t[s]", "time goes back (0.0005 s after 0.001 s)"),
    "missing column": ("\n".join(",".join(c for c in ln.split(",")[:3] + ln.split(",")[4:]) for ln in lines(GOOD)) + "\n",
                       "row 1, column gyro", "missing"),
    "NaN": (with_row(2, "0.001,nan,0.0,0.1,,,,"), "row 3, column enc_R[rad]", "'nan' is not a finite number"),
    # A cell that parses but is no reading: above its quantity's magnitude limit (in SI).
    "a huge gyro rate": (with_row(2, "0.001,0.001,0.0,1e308,,,,"), "row 3, column gyro[rad/s]", "above 1000 rad/s in magnitude"),
    "a huge heading": (with_row(6, "0.005,0.005,0.002,0.1,-0.002,0.0001,0.0,1e308"), "row 7, column fix_theta[rad]",
                       "above 1e+06 rad in magnitude"),
    "a huge truth": (with_truth(4, "1e308,0.0,0.0"), "row 5, column true_x[m]", "above 1e+07 m in magnitude"),
    "a huge position in mm": (GOOD.replace("fix_x[m]", "fix_x[mm]").replace("-0.002,0.0001,", "-0.002,2e10,"),
                              "row 7, column fix_x[mm]", "'2e10' is above 1e+07 m"),
    "a fix time twice": (with_row(6, "0.005,0.005,0.002,0.1,-0.007,0.0001,0.0,0.0"), "row 7, column fix_time[s]",
                         "a second fix describing -0.007 s"),
    "text in a cell": (with_row(2, "0.001,0.001,zero,0.1,,,,"), "row 3, column enc_L[rad]", "not a finite number"),
    "wrong unit": (GOOD.replace("gyro[rad/s]", "gyro[m/s]"), "row 1, column gyro[m/s]", "unit 'm/s'"),
    "no unit": (GOOD.replace("gyro[rad/s]", "gyro"), "row 1, column 4", "NAME[UNIT]"),
    "unknown column": (GOOD.replace("gyro[rad/s]", "gyroscope[rad/s]"), "row 1, column gyroscope[rad/s]", "unknown column"),
    "half a fix": (with_row(4, "0.003,0.003,0.001,0.1,0.0,0.0,,0.0"), "row 5, column fix_y[m]", "empty while"),
    "a fix from the future": (with_row(4, "0.003,0.003,0.001,0.1,0.01,0.0,0.0,0.0"), "row 5, column fix_time[s]", "after it arrived"),
    "a reading twice": (with_row(3, "0.001,0.002,0.001,0.1,,,,"), "row 4, column t[s]", "a second encoders reading"),
    "empty time": (with_row(3, ",0.002,0.001,0.1,,,,"), "row 4, column t[s]", "empty"),
    "encoder counts": (GOOD.replace("enc_R[rad]", "enc_R[counts]"), "row 1, column enc_R[counts]", None),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_bad_csv_log_is_one_line_naming_the_row_and_the_column(case, tmp_path, capsys):
    text, where, reason = CASES[case]
    log = tmp_path / "log.csv"
    log.write_text(text)
    out = tmp_path / "out"
    if case == "encoder counts":
        # counts are read with the suite's counts_per_rev: a good log in counts replays (exit 3: without
        # truth its error cannot be judged)
        assert main(["replay", "--log", str(log), "--out", str(out), "--no-plots", "--impl", "c"]) == 3
        assert (out / "summary.json").is_file()
        return
    code = main(["replay", "--log", str(log), "--out", str(out), "--no-plots"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert str(log) in err[0] and f"key '{where}" in err[0] and reason in err[0], err[0]
    assert "np." not in err[0], err[0]  # plain numbers, not numpy's reprs
    assert not out.exists()


def test_a_huge_log_is_refused_before_it_is_read(tmp_path, capsys, monkeypatch):
    from wmr_codegen.replay import log as log_mod

    monkeypatch.setattr(log_mod, "MAX_BYTES", 100)
    p = tmp_path / "log.csv"
    p.write_text(GOOD)
    code = main(["replay", "--log", str(p), "--out", str(tmp_path / "out"), "--no-plots"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "above the limit" in err and str(p) in err


def test_a_log_too_long_for_the_grid_names_its_time(tmp_path, capsys):
    p = tmp_path / "log.csv"
    p.write_text(GOOD.replace("0.005,0.005,0.002,0.1,-0.002", "20000.0,0.005,0.002,0.1,-0.002"))
    code = main(["replay", "--log", str(p), "--out", str(tmp_path / "out"), "--no-plots", "--rate", "1000"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "above the limit of 1e+07" in err


def test_a_good_log_replays_and_writes_its_outputs(tmp_path, capsys):
    p = tmp_path / "log.csv"
    p.write_text(GOOD)
    out = tmp_path / "out"
    assert main(["replay", "--log", str(p), "--out", str(out), "--impl", "c"]) == 3  # written; no truth to judge it by
    names = {f.name for f in out.iterdir()}
    assert {"estimate.csv", "innovations.csv", "summary.json", "log.csv", "manifest.json", "trajectory.png", "innovations.png"} <= names
    assert "errors.png" not in names  # no truth in this log
    # replay refuses to replace another command's output
    sim_like = tmp_path / "gen"
    sim_like.mkdir()
    (sim_like / "manifest.json").write_text('{"generator": "wmr-codegen", "kind": "simulate"}')
    assert main(["replay", "--log", str(p), "--out", str(sim_like), "--no-plots"]) == 2
