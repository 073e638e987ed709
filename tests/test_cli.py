import csv
import json

import pytest

from workbench.cli import main


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_simulate_json_schema(capsys):
    code, out, _ = run(capsys, "simulate", "--controller", "passive", "--road", "bump",
                         "--json")
    assert code == 0
    data = json.loads(out)
    assert {"controller", "road", "backend", "parameters", "metrics", "constraints",
            "diverged", "diverged_at", "wall_seconds_per_run"} <= data.keys()
    assert set(data["parameters"]) >= {
        "m_s", "m_u", "k_s", "delta_s", "k_u", "c_s", "c_u", "tau", "dt", "control_period",
        "duration", "k1", "k2", "r", "theta_min", "theta_max", "theta_hat0", "e2_theta",
        "speed", "seed"}
    assert set(data["metrics"]) == {
        "rms_sprung_acc", "peak_sprung_acc", "settling_time", "rms_suspension_travel",
        "max_suspension_travel", "rms_dynamic_tire_load", "max_dynamic_tire_load_ratio",
        "rms_tracking_error"}
    assert data["metrics"]["rms_sprung_acc"] == pytest.approx(0.7868, rel=0.01)
    assert data["parameters"]["speed"] is None and data["diverged"] is False


def test_simulate_repeat_and_options(capsys):
    code, out, _ = run(capsys, "simulate", "--road", "iso-c", "--speed", "10", "--seed", "4",
                       "--duration", "0.5", "--repeat", "3", "--k1", "5", "--e2-theta", "true",
                       "--json")
    data = json.loads(out)
    assert code == 0 and data["repeat"] == 3 and data["wall_seconds_per_run"] > 0
    assert data["parameters"]["speed"] == 10.0 and data["parameters"]["seed"] == 4
    assert data["parameters"]["k1"] == 5.0 and data["parameters"]["e2_theta"] == "true"
    code, out, _ = run(capsys, "simulate", "--duration", "0.5")
    assert code == 0 and "rms_sprung_acc" in out


@pytest.mark.parametrize("argv, words", [
    (["simulate", "--tau", "-0.01"], "tau must be >= 0"),
    (["simulate", "--tau", "0.01005"], "tau must be >= 0 and a whole multiple"),
    (["simulate", "--theta-min", "0.004", "--theta-max", "0.003"], "theta_min must be <"),
    (["simulate", "--m-s", "0"], "m_s must be > 0"),
    (["simulate", "--m-u", "-45"], "m_u must be > 0"),
    (["simulate", "--k-s", "-1"], "k_s must be > 0"),
    (["simulate", "--k-u", "0"], "k_u must be > 0"),
    (["simulate", "--controller", "lqr"], "invalid choice: 'lqr'"),
    (["simulate", "--road", "gravel"], "invalid choice: 'gravel'"),
    (["simulate", "--dt", "0"], "dt must be > 0"),
    (["simulate", "--dt=-1e-4"], "dt must be > 0"),
    (["simulate", "--speed", "-5", "--road", "iso-c"], "speed must be > 0"),
    (["simulate", "--speed", "5"], "speed and seed apply only"),
    (["simulate", "--seed", "-2", "--road", "iso-c"], "must be an integer >= 0"),
    (["simulate", "--repeat", "0"], "must be an integer >= 1"),
    (["simulate", "--duration", "0"], "duration must be > 0"),
    (["simulate", "--dt", "abc"], "invalid float value"),
    (["simulate", "--reference", "x+"], "reference must be an expression in t"),
    (["simulate", "--backend", "gpu"], "invalid choice: 'gpu'"),
    (["road", "--road", "iso-c", "--out", "/nonexistent/dir/q.csv"], "out: cannot write"),
    (["road", "--road", "bump", "--out", "x.csv", "--step", "0"], "step must be > 0"),
    (["frobnicate"], "invalid choice"),
])
def test_bad_input_one_line_exit_2(capsys, argv, words):
    code, _, err = run(capsys, *argv)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert words in lines[0]
    assert "Traceback" not in err


def test_road_csv(tmp_path, capsys):
    path = tmp_path / "q.csv"
    code, _, _ = run(capsys, "road", "--road", "iso-c", "--duration", "1", "--out", str(path))
    assert code == 0
    rows = list(csv.reader(path.read_text().splitlines()))
    assert rows[0] == ["t", "q", "qdot"] and len(rows) == 1 + 1001
    path = tmp_path / "b.csv"
    run(capsys, "road", "--road", "bump", "--step", "0.005", "--out", str(path))
    rows = list(csv.reader(path.read_text().splitlines()))
    peak = max(float(r[1]) for r in rows[1:])
    assert peak == pytest.approx(0.05, rel=1e-6)
    assert not list(tmp_path.glob("*.partial"))


def test_help_on_every_command(capsys):
    for command in ("simulate", "table3", "road", "reproduce"):
        with pytest.raises(SystemExit) as exc:
            main([command, "--help"])
        assert exc.value.code == 0
        assert "usage" in capsys.readouterr().out
