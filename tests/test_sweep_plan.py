"""`cmp-lab sweep` without running an experiment: parameters, grids, random draws, TOML, the checks
before any run (one line, exit code 2), the results files and the summary figure."""

from __future__ import annotations

import argparse
import csv
import json

import pytest

from app.cli import main
from app.sweep import add_arguments
from app.sweep.experiment import first_divergence, flatten
from app.sweep.grid import SweepError, axes_from, options, parse_axis, runs
from app.sweep.plan import plan
from app.sweep.results import JOURNAL, TABLE, Results, read_journal
from app.sweep.summary import save
from cmp.params import bounds_of
from cmp.torque_primitive import TPParams


def sweep_args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_arguments(p)
    return p.parse_args(["--out", "unused", *argv])


def values(text: str, name: str = "kp") -> tuple:
    return parse_axis(name, text, options()).values


def test_values_are_lists_ranges_and_log_ranges_of_the_options_type():
    """a,b,c is a list, lo:hi:n n evenly spaced values, :log geometric ones; ints stay ints."""
    assert values("60,100,150") == (60.0, 100.0, 150.0)
    assert values("0.5:3:6", "link_mass") == (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)
    assert values("10:1000:3:log") == (10.0, 100.0, 1000.0)
    assert values("0.1:0.3:3", "lead") == (0.1, 0.2, 0.3)  # tidy, not 0.30000000000000004
    assert values("2:8:4", "n_targets") == (2, 4, 6, 8) and all(type(v) is int for v in values("2:8:4", "n_targets"))
    assert values("true,false", "gravity") == (True, False)
    assert values("true", "generalisation") == (True,) and values("true", "no-bump") == (True,)
    assert values("planar3,panda", "robot") == ("planar3", "panda")


def test_a_run_is_the_reproduce_command_line_of_its_parameters():
    """Each run's argv is reproduce's own (on/off options as --x/--no-x), and its id is stable."""
    axes = axes_from(["kp=60,100", "gravity=true,false", "n-targets=3", "lambda=0.98"], None)
    specs = runs(axes)
    assert len(specs) == 4
    assert specs[1].argv == ["--kp", "60.0", "--no-gravity", "--n-targets", "3", "--lambda", "0.98"]
    assert specs[0].command.startswith("cmp-lab reproduce --no-figures --kp 60.0 --gravity")
    again = runs(axes_from(["n_targets=3", "lambda=0.98", "gravity=true,false", "kp=60,100"], None))
    assert {s.run_id for s in again} == {s.run_id for s in specs}  # the order of --param is not the run
    assert len({s.run_id for s in specs}) == 4


def test_random_draws_are_seeded_inside_the_ranges():
    """--random N draws N runs from the ranges and lists, the same for the same seed."""
    axes = axes_from(["kp=50:200:2", "n_targets=2:6:2", "law=cmp-lab,paper"], None)
    a, b, c = runs(axes, 12, seed=1), runs(axes, 12, seed=1), runs(axes, 12, seed=2)
    assert [s.run_id for s in a] == [s.run_id for s in b] != [s.run_id for s in c]
    for s in a:
        p = dict(s.params)
        assert 50 <= p["kp"] <= 200 and 2 <= p["n_targets"] <= 6 and p["law"] in ("cmp-lab", "paper")
        assert type(p["n_targets"]) is int


def test_a_toml_file_gives_the_same_runs_as_the_command_line(tmp_path):
    """[params] in a file is --param; --param overrides a file's parameter; random and seed too."""
    f = tmp_path / "sweep.toml"
    f.write_text('random = 0\n[params]\nkp = [60, 100, 150]\nlink_mass = "0.5:3:6"\nn_targets = 2\n')
    from_file = plan(sweep_args("--config", str(f)))
    from_cli = plan(sweep_args("--param", "kp=60,100,150", "--param", "link_mass=0.5:3:6", "--param", "n_targets=2"))
    assert [s.run_id for s in from_file.specs] == [s.run_id for s in from_cli.specs]
    assert len(from_file.specs) == 18 and from_file.swept == ["kp", "link_mass"]
    override = plan(sweep_args("--config", str(f), "--param", "kp=70"))
    assert {dict(s.params)["kp"] for s in override.specs} == {70.0}


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--param", "kpp=1"], "unknown parameter 'kpp' (did you mean kp?)"),
        (["--param", "quick=true"], "unknown parameter 'quick'"),
        (["--param", "kp="], "kp: empty list of values"),
        (["--param", "link_mass=0.5:3:0"], "link_mass: empty range '0.5:3:0'"),
        (["--param", "kp=1e8"], "kp must be finite and in [0, 1e7] N/m, got 100000000.0"),
        (["--param", "workers=2"], "unknown parameter 'workers'"),
        (["--param", "alpha_t=-1"], "alpha_t must be finite and in [0, 10000] 1/s^2"),
        (["--param", "lambda=0.3"], "lam must be finite and in [0.5, 1], got 0.3"),
        (["--param", "link_mass=0.5,-1"], "link_mass must be finite and in [0.001, 1000] kg, got -1.0"),
        (["--param", "inertia_scale=1e5"], "inertia_scale must be finite and in [0.001, 1000]"),
        (["--param", "n_targets=0"], "n_targets must be in [1, 64]"),
        (["--param", "radius=3"], "out of the arm's reach"),
        (["--param", "iterations=0"], "iterations must be at least 1"),
        (["--param", "n_targets=2:8:5"], "n_targets takes integers: '2:8:5' gives 3.5"),
        (["--param", "law=mine"], "law is one of cmp-lab, eq10, paper"),
        (["--param", "kp"], "--param takes name=values"),
        ([], "nothing to sweep"),
        (["--param", "kp=60", "--address", "auto"], "--address is for --backend ray"),
        (["--param", "kp=60", "--workers", "0"], "--workers takes a number >= 1"),
    ],
)
def test_bad_input_is_one_line_and_exit_code_2_before_any_run(tmp_path, capsys, argv, message):
    """An unknown parameter, an empty range, a value out of its cmp dataclass's range: one line, exit 2."""
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exit_:
        main(["sweep", "--out", str(out), *argv])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("cmp-lab sweep: ") and "\n" not in err and message in err, err
    assert not out.exists()  # nothing ran, nothing was written


def test_the_range_in_the_message_is_the_dataclass_own(tmp_path, capsys):
    """A learning parameter's range comes from its cmp dataclass field, not a table of the sweep."""
    with pytest.raises(SystemExit):
        main(["sweep", "--out", str(tmp_path / "o"), "--param", "beta_t=2e4"])
    assert bounds_of(TPParams, "beta_t").describe() in capsys.readouterr().err


def test_an_unreachable_ray_address_is_an_error_before_any_run(tmp_path, capsys):
    """Nothing listening at --address: one line, exit 2, no results folder."""
    pytest.importorskip("ray")
    import socket

    with socket.socket() as s:  # a port nothing listens on: bound, never listening
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        with pytest.raises(SystemExit) as exit_:
            main(
                ["sweep", "--out", str(tmp_path / "o"), "--param", "kp=60", "--backend", "ray"]
                + ["--address", f"127.0.0.1:{port}"]
            )
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"cmp-lab sweep: cannot reach the Ray cluster at 127.0.0.1:{port}") and "\n" not in err
    assert not (tmp_path / "o").exists()


def test_metrics_flatten_to_dotted_numeric_columns():
    """Every number under a dotted key (iterations by their number), strings left out, NaN as None."""
    m = {
        "law": "cmp-lab",
        "iterations": [
            {"iteration": 1, "mean_rms_error_m": 0.2, "diverged": []},
            {"iteration": 2, "mean_rms_error_m": None},
        ],
        "wall": {"ratio": 2.5, "accuracy_matched": True, "wall_point_m": [1.0, 2.0]},
        "tp_vs_id_relative_rms_per_target": [0.1, float("nan")],
        "readapt_iterations": None,
    }
    assert flatten(m) == {
        "iterations.1.mean_rms_error_m": 0.2,
        "iterations.2.mean_rms_error_m": None,
        "wall.ratio": 2.5,
        "wall.accuracy_matched": True,
        "wall.wall_point_m.0": 1.0,
        "wall.wall_point_m.1": 2.0,
        "tp_vs_id_relative_rms_per_target.0": 0.1,
        "tp_vs_id_relative_rms_per_target.1": None,
        "readapt_iterations": None,
    }
    assert first_divergence(m) is None
    m["iterations"][1]["diverged"] = ["target 1: joint speed 206 rad/s > 50"]
    assert first_divergence(m) == "iteration 2: target 1: joint speed 206 rad/s > 50"


def row(run_id: str, kp: float, status: str = "ok", **figures) -> dict:
    return {"run_id": run_id, "kp": kp, "status": status, "error": "", "seconds": 1.0, "host": "h", **figures}


def test_results_survive_a_torn_journal_line_and_resume(tmp_path):
    """A row is in the journal as soon as it is added; a torn last line (a kill mid-write) is
    skipped, the next row starts on a line of its own, and a new Results knows what is done."""
    r = Results(tmp_path, ["a", "b", "c"], min_interval=3600)
    r.add(row("a", 60.0, converged_mean_rms_error_m=1e-4))
    r.write_table()
    r.add(row("b", 100.0, wall={"no": 1}))  # not yet in the table (min_interval): in the journal
    r._journal.close()
    with open(tmp_path / JOURNAL, "ab") as f:
        f.write(b'{"run_id": "c", "sta')  # the kill
    with open(tmp_path / TABLE, newline="") as f:
        assert [x["run_id"] for x in csv.DictReader(f)] == ["a"]
    again = Results(tmp_path, ["a", "b", "c"])
    assert again.done("a") and again.done("b") and not again.done("c")
    again.add(row("c", 150.0, status="crashed"))
    again.close()
    assert [x["run_id"] for x in read_journal(tmp_path / JOURNAL)] == ["a", "b", "c"]
    with open(tmp_path / TABLE, newline="") as f:
        table = list(csv.DictReader(f))
    assert [x["run_id"] for x in table] == ["a", "b", "c"]
    assert list(table[0])[:7] == ["run_id", "kp", "status", "error", "seconds", "host", "converged_mean_rms_error_m"]
    assert table[0]["converged_mean_rms_error_m"] == "0.0001" and table[1]["converged_mean_rms_error_m"] == ""
    assert not Results(tmp_path).done("c")  # a crashed run is run again by the next sweep
    assert not list(tmp_path.glob(".*.tmp"))


def test_floats_are_written_so_that_they_read_back_bit_identical(tmp_path):
    """results.csv and the journal hold repr(float): a row read back is the row."""
    x = 0.1 + 0.2
    r = Results(tmp_path)
    r.add(row("a", 60.0, figure=x, big=float("inf")))
    r.close()
    with open(tmp_path / TABLE, newline="") as f:
        cells = next(csv.DictReader(f))
    assert float(cells["figure"]) == x and cells["big"] == "inf"
    assert json.loads((tmp_path / JOURNAL).read_text())["figure"] == x


@pytest.mark.slow
def test_the_summary_draws_curves_for_one_parameter_and_heatmaps_for_two(tmp_path):
    """summary.png for one and two swept parameters (rows read back as text included); none for zero."""
    rows = [
        row(f"r{i}", kp, converged_mean_rms_error_m=1e-4 * (i + 1), readapt_iterations=3, **{"wall.ratio": 2.0})
        for i, kp in enumerate([60.0, 100.0, 150.0])
    ]
    rows[1] = {k: str(v) for k, v in rows[1].items()}  # as read back from results.csv
    assert save(rows, ["kp"], tmp_path / "one.png").stat().st_size > 10_000
    two = [r | {"link_mass": m} for r in rows for m in (0.5, 1.0)]
    assert save(two, ["kp", "link_mass"], tmp_path / "two.png").stat().st_size > 10_000
    three = [r | {"lead": 0.1} for r in two] + [r | {"lead": 0.2} for r in two]
    assert save(three, ["kp", "link_mass", "lead"], tmp_path / "three.png").stat().st_size > 10_000
    assert save(rows, [], tmp_path / "none.png") is None and not (tmp_path / "none.png").exists()


def test_bad_toml_and_unknown_keys_are_errors(tmp_path):
    """A file that is not TOML, or has a key other than params/random/seed: SweepError with the file."""
    f = tmp_path / "s.toml"
    f.write_text("[params\nkp = 1")
    with pytest.raises(SweepError, match="not valid TOML"):
        plan(sweep_args("--config", str(f)))
    f.write_text("workers = 2\n[params]\nkp = 1")
    with pytest.raises(SweepError, match="unknown key 'workers'"):
        plan(sweep_args("--config", str(f)))
    f.write_text("[params]\nkp = []")
    with pytest.raises(SweepError, match="kp: empty list"):
        plan(sweep_args("--config", str(f)))


def test_reproduce_takes_the_learning_parameters_on_top_of_its_law():
    """--kp, --lambda, --n-kernels ... set the scenario's CMPParams; none set leaves the law itself."""
    from app.reproduce import scenario_from_args
    from app.sweep.grid import reproduce_parser
    from cmp.experiments import LAWS

    p = reproduce_parser()
    assert scenario_from_args(p.parse_args([])).cmp is LAWS["cmp-lab"]
    sc = scenario_from_args(p.parse_args(["--kp", "60", "--lambda", "0.98", "--n-kernels", "30", "--law", "paper"]))
    assert sc.cmp.gains.kp == 60.0 and sc.cmp.gains.kd == LAWS["paper"].gains.kd
    assert sc.cmp.tp.regression.lam == 0.98 and sc.cmp.tp.basis.n == 30
    assert sc.cmp.tp.alpha_t == LAWS["paper"].tp.alpha_t and sc.cmp.posture is None  # the rest: the paper's law


def test_a_database_file_that_is_not_sqlite_is_an_error_before_any_run(tmp_path, capsys):
    """--database on a file that is not a CMP database: one line, exit 2, the file untouched."""
    db = tmp_path / "notes.db"
    db.write_bytes(b"my notes, not a database\n")
    with pytest.raises(SystemExit) as exit_:
        main(["sweep", "--out", str(tmp_path / "o"), "--param", "kp=60", "--database", str(db)])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"cmp-lab sweep: --database {db}: ") and "\n" not in err
    assert db.read_bytes() == b"my notes, not a database\n" and not (tmp_path / "o").exists()
