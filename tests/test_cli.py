import csv
import json
import os
import subprocess
import sys

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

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
        "rms_tracking_error", "wk_rms_sprung_acc", "vdv_sprung_acc", "mtvv_sprung_acc",
        "crest_factor_sprung_acc"}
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
    (["simulate", "--tau", "-0.01"], "tau must be in [0, 1000] s"),
    (["simulate", "--tau", "0.01005"], "tau must be >= 0 and a whole multiple"),
    (["simulate", "--theta-min", "0.004", "--theta-max", "0.003"], "theta_min must be <"),
    (["simulate", "--m-s", "0"], "m_s must be in [0.001, 1e+06] kg"),
    (["simulate", "--m-u", "-45"], "m_u must be in [0.001, 1e+06] kg"),
    (["simulate", "--k-s", "-1"], "k_s must be in (0, 1e+09] N/m"),
    (["simulate", "--k-u", "0"], "k_u must be in (0, 1e+10] N/m"),
    (["simulate", "--controller", "pid"], "controller must be one of"),
    (["simulate", "--road", "gravel"], "invalid choice: 'gravel'"),
    (["simulate", "--dt", "0"], "dt must be in [1e-09, 1] s"),
    (["simulate", "--dt=-1e-4"], "dt must be in [1e-09, 1] s"),
    (["simulate", "--speed", "-5", "--road", "iso-c"], "speed must be in [0.01, 1000] m/s"),
    (["simulate", "--speed", "5"], "speed and seed apply only"),
    (["simulate", "--seed", "-2", "--road", "iso-c"], "seed must be an integer in [0, 2^63 - 1]"),
    (["simulate", "--repeat", "0"], "repeat must be an integer in [1, 1000]"),
    (["simulate", "--duration", "0"], "duration must be in (0, 1e+06] s"),
    (["simulate", "--dt", "abc"], "dt must be a number in ASCII decimal notation"),
    (["simulate", "--reference", "x+"], "reference: "),
    (["simulate", "--backend", "gpu"], "invalid choice: 'gpu'"),
    (["road", "--road", "iso-c", "--out", "/nonexistent/dir/q.csv"], "out: cannot write"),
    (["road", "--road", "bump", "--out", "x.csv", "--step", "0"], "step must be in [1e-09, 1] s"),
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


# --- hostile input (issue: hardening) ----------------------------------------------------



HOSTILE = ["nan", "NaN", "inf", "-inf", "+Infinity", "1e308", "-1e308", "1e-400", "", " ",
           "0x10", "1_000", "١٢", "\x00", "$(touch pwned)", "1;2", "1e", "--", "9" * 400,
           "0.01*2", "__import__('os')", "1e308*10"]


def _one_error_line(code, err):
    lines = err.strip().splitlines()
    return code == 2 and len(lines) == 1 and lines[0].startswith("error: ") \
        and "Traceback" not in err


@pytest.fixture
def instant_backend(monkeypatch):
    """The python backend replaced by zeros: the CLI's parsing and validation are under
    test, not the numbers (and no example may start a long run)."""
    from workbench.sim import simulation
    monkeypatch.setitem(simulation.BACKENDS, "python", _zero_prepare)


NUMERIC_FLAGS = ["--m-s", "--m-u", "--k-s", "--delta-s", "--k-u", "--c-s", "--c-u", "--g",
                 "--z-max", "--k1", "--k2", "--r", "--theta-min", "--theta-max",
                 "--theta-hat0", "--tau", "--control-period", "--speed"]


@pytest.mark.parametrize("flag", ["--m-s", "--k1", "--tau", "--speed", "--dt", "--duration",
                                  "--seed", "--repeat", "--reference"])
@pytest.mark.parametrize("text", HOSTILE)
def test_hostile_flag_values_exit_2_without_traceback(capsys, instant_backend, flag, text,
                                                      tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv = ["simulate", "--duration", "0.002", flag, text]
    if flag == "--speed":
        argv += ["--road", "iso-c"]
    code, _, err = run(capsys, *argv)
    assert code in (0, 2), err
    assert "Traceback" not in err
    if code == 2:
        assert _one_error_line(code, err), err
    assert not (tmp_path / "pwned").exists()


@settings(max_examples=100, deadline=None)
@given(flag=st.sampled_from([*NUMERIC_FLAGS, "--reference"]), text=st.text(max_size=40))
def test_any_flag_string_runs_or_gives_one_error_line(flag, text):
    import contextlib
    import io

    from workbench.sim import simulation
    patch = pytest.MonkeyPatch()
    real = simulation.BACKENDS["python"]
    try:
        patch.setitem(simulation.BACKENDS, "python", _zero_prepare)
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            code = main(["simulate", "--duration", "0.002", "--road", "iso-c", "--json",
                         flag, text] if flag == "--speed" else
                        ["simulate", "--duration", "0.002", "--json", flag, text])
    finally:
        patch.undo()
    assert simulation.BACKENDS["python"] is real
    assert code in (0, 2) and "Traceback" not in err.getvalue()
    if code == 2:
        assert _one_error_line(code, err.getvalue()), err.getvalue()


def _zero_prepare(loop):
    import numpy as np

    steps = loop.settings.steps

    def run(road, reference):
        out = {name: np.zeros(steps) for name in loop.rows}
        out.update(final_state=np.zeros(len(loop.plant.states)), steps=steps,
                   diverged_at=None)
        return out
    return run


@pytest.mark.parametrize("argv, words", [
    (["simulate", "--tau", "1e308"], "tau must be in [0, 1000] s"),
    (["simulate", "--duration", "1e308"], "duration must be in (0, 1e+06] s"),
    (["simulate", "--k-u", "1e308"], "k_u must be in (0, 1e+10] N/m"),
    (["simulate", "--k1", "1e308"], "k1 must be in (0, 1e+06] 1/s"),
    (["simulate", "--dt", "1e-12", "--duration", "1e-4", "--tau", "0"], "dt must be in"),
    (["simulate", "--dt", "1e-9", "--duration", "0.1", "--tau", "0"],
     "duration/dt: a run of 100000000 RK4 steps needs about"),
    (["simulate", "--reference", "9**9**9**9"], "reference: exponent towers"),
    (["simulate", "--reference", "exec('1')"], "reference: unexpected character"),
    (["simulate", "--reference", "exec(1)"], "reference: unknown name 'exec'"),
    (["simulate", "--reference", "log(t)"], "reference: x1r(t) is not a finite real"),
    (["road", "--out", "x.csv", "--step", "1e-9", "--duration", "1e5"],
     "duration/step: a profile of"),
    (["road", "--out", "x.csv", "--step", "2"], "step must be in [1e-09, 1] s"),
    (["road", "--out", "x.csv", "--step", "1e-320"],
     "step must be 0 or of magnitude >= 2.22507e-308"),
    (["freq", "--tau", "1e-30"], "tau must be in [1e-06, 1000] s"),
    (["freq", "--omega-min", "1e-300", "--omega-max", "1e-299"], "omega_min and omega_max"),
    (["simulate", "--reference", "1e200*t"], "reference: |x1r(t)| must stay within 1 m"),
    (["simulate", "--reference", "max(t, 2*t, 3*t, 4*t, 5*t, 6*t, 7*t, 8*t, 9*t)"],
     "reference: at most 16 function calls and 8 min/max arguments"),
    (["simulate", "--road", "iso-c", "--speed", "4.9e-324"],
     "speed must be 0 or of magnitude >= 2.22507e-308"),
    (["road", "--out", "x.csv", "--step", "1e-9", "--duration", "100"],
     "duration/step: a profile of"),
    (["margin", "--k1", "nan"], "k1 must be a number in ASCII decimal notation"),
    (["margin", "--k1", "1e999"], "k1 must be a finite number"),
])
def test_defects_of_the_hardening_issue_are_clear_errors(capsys, argv, words, tmp_path,
                                                         monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("WORKBENCH_MEMORY_BUDGET", raising=False)
    code, _, err = run(capsys, *argv)
    assert _one_error_line(code, err), err
    assert words in err
    assert list(tmp_path.iterdir()) == []


def test_margin_at_a_huge_gain_is_finite_standard_json_and_text(capsys):
    code, out, _ = run(capsys, "margin", "--k1", "1e6", "--json")
    assert code == 0 and "Infinity" not in out and "NaN" not in out
    margins = json.loads(out)["margins"]
    assert 0 < margins["adaptive"]["delay_margin"] < 0.01  # simulate --k1 1e6 diverges
    code, out, err = run(capsys, "margin", "--k1", "1e6")
    assert code == 0 and "adaptive" in out and not err


def test_warnings_in_json_and_on_stderr(capsys):
    code, out, _ = run(capsys, "simulate", "--m-s", "600", "--duration", "0.01", "--json")
    warnings = json.loads(out)["warnings"]
    assert code == 0 and any("outside [theta_min, theta_max]" in w for w in warnings)
    code, out, err = run(capsys, "simulate", "--m-s", "600", "--duration", "0.01")
    assert code == 0 and err.startswith("warning: theta = 1/m_s")
    code, out, _ = run(capsys, "simulate", "--duration", "0.01", "--json")
    assert json.loads(out)["warnings"] == []


@pytest.mark.parametrize("kind", ["symlink", "fifo", "device"])
def test_road_out_refuses_special_files(tmp_path, capsys, kind):
    target = tmp_path / "target.csv"
    target.write_text("mine")
    path = tmp_path / "rd.csv"
    if kind == "symlink":
        path.symlink_to(target)
    elif kind == "fifo":
        os.mkfifo(path)
    else:
        path = "/dev/null"
    code, _, err = run(capsys, "road", "--out", str(path))
    assert _one_error_line(code, err) and "not a regular file" in err
    assert target.read_text() == "mine"
    if kind == "symlink":
        assert path.is_symlink()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        {"target.csv", "rd.csv"} if kind != "device" else {"target.csv"})


def test_road_out_keeps_a_users_partial_file_and_the_mode(tmp_path, capsys):
    partial = tmp_path / "rd.csv.partial"
    partial.write_text("the user's")
    out = tmp_path / "rd.csv"
    out.write_text("old")
    out.chmod(0o640)
    assert run(capsys, "road", "--out", str(out), "--duration", "0.1")[0] == 0
    assert partial.read_text() == "the user's"
    assert out.read_text().startswith("t,q,qdot") and (out.stat().st_mode & 0o777) == 0o640
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rd.csv", "rd.csv.partial"]


def test_iso_road_longer_than_the_default_period_does_not_repeat(tmp_path, capsys):
    import numpy as np
    out = tmp_path / "rd.csv"
    assert run(capsys, "road", "--road", "iso-c", "--duration", "150", "--step", "0.01",
               "--out", str(out))[0] == 0
    q = np.loadtxt(out, delimiter=",", skiprows=1)[:, 1]
    # 100 s apart (the old period) the profile differs.
    assert np.max(np.abs(q[:5001] - q[10000:15001])) > 1e-3


def _workbench(*argv, **kwargs):
    return subprocess.Popen([sys.executable, "-m", "workbench.cli", *argv],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            **kwargs)


def test_closed_stdout_is_not_a_traceback(tmp_path):
    process = _workbench("simulate", "--controller", "passive", "--duration", "0.01",
                         "--json", cwd=tmp_path)
    process.stdout.close()  # `| head -1` gone before the first write
    err = process.stderr.read()
    process.stderr.close()
    assert process.wait(timeout=120) == 141, err
    assert "Traceback" not in err and "BrokenPipe" not in err


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.startswith("workbench ")


def test_version_names_the_installed_package(capsys):
    from importlib.metadata import version
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"workbench {version('suspension-workbench')}"


def test_help_shows_the_unit_of_every_physical_parameter(capsys):
    """Every real parameter flag of every plant and controller shows ``[unit]`` (from the
    parameters' ranges) and its allowed interval; the run options show theirs."""
    import re
    from dataclasses import fields as dataclass_fields

    from workbench.controllers.registry import CONTROLLERS
    from workbench.models.registry import PLANTS
    for command in ("simulate", "freq", "margin", "table3", "sweep", "codegen", "bench"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        text = re.sub(r"\s+", " ", capsys.readouterr().out)
        for owner in (*PLANTS.values(), *CONTROLLERS.values()):
            cls = owner.parameters
            for f in dataclass_fields(cls):
                if f.name in cls.choices:
                    continue
                interval = cls.ranges[f.name]
                flag = f"--{f.name.replace('_', '-')} X"
                assert f"{flag} [{interval.unit or '1'}] in " in text, (command, flag)
    with pytest.raises(SystemExit):
        main(["simulate", "--help"])
    text = re.sub(r"\s+", " ", capsys.readouterr().out)
    for option, unit in (("--tau", "[s]"), ("--dt", "[s]"), ("--control-period", "[s]"),
                         ("--duration", "[s]"), ("--speed", "[m/s]"), ("--reference", "[m]")):
        # the unit within the option's own help (before the next " --option")
        assert re.search(re.escape(option) + r" \S+ (?:(?! --).)*?" + re.escape(unit),
                         text), option


def test_table3_and_compare_csv_refuse_a_bad_name_before_the_work(tmp_path, capsys):
    for argv in (["table3", "--csv", str(tmp_path / "t.txt")],
                 ["compare", "--csv", str(tmp_path / "c.json")]):
        code, _, err = run(capsys, *argv)
        assert code == 2 and "csv: the file must end in .csv" in err
    assert not list(tmp_path.iterdir())


def test_one_sub_command_per_command_module():
    """Every module of ``workbench/cli/`` that defines ``configure`` or ``run`` is a command
    with both, listed in ``COMMANDS`` under its own name; ``build_parser`` has exactly those
    sub-commands, in that order, each running its module's ``run`` (the table cannot
    drift from the modules)."""
    import importlib
    import pkgutil

    from workbench import cli
    modules = {info.name: importlib.import_module(f"workbench.cli.{info.name}")
               for info in pkgutil.iter_modules(cli.__path__) if info.name != "__main__"}
    commands = {name: module for name, module in modules.items()
                if hasattr(module, "configure") or hasattr(module, "run")}
    assert len(commands) == 15 and set(commands) == set(cli.COMMANDS)
    for name, module in cli.COMMANDS.items():
        assert module is commands[name], name
        assert callable(module.configure) and callable(module.run), name
        assert isinstance(module.HELP, str) and module.HELP, name
    shared = set(modules) - set(commands)
    assert {"option_types", "parameter_options", "deprecated_options", "error_output"} <= shared
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert list(sub.choices) == list(cli.COMMANDS)
    helps = {action.dest: action.help for action in sub._choices_actions}
    for name, module in cli.COMMANDS.items():
        assert sub.choices[name].get_default("func") is module.run, name
        assert helps[name] == module.HELP, name
