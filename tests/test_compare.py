"""Tests of toolkit.compare: starts, rows, robustness, the report and ``desn compare``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from toolkit._errors import ConfigError
from toolkit.cli import main as _desn_main
from toolkit.compare import CompareOptions, attractor_starts, compare, write_report
from toolkit.experiments import CONTROLLERS, get_experiment, perturbed
from toolkit.plants import Lorenz63, MackeyGlass

REQUIRED = {"controller", "starts", "successes", "final_error", "mean_error", "window", "control_rms",
            "control_max", "step_seconds_median", "step_seconds_p95", "design_seconds", "needs"}


def compare_main(argv):
    return _desn_main(["compare", *argv])


def get_task(name):
    return get_experiment(name).compare


def _quick(name="lorenz-uss", **changes):
    """An experiment whose comparison is shortened for tests."""
    base = dict(duration=6.0, window=2.0, span=60.0)
    base.update(changes)
    exp = get_experiment(name)
    return exp.replace(compare=exp.compare.replace(**base))


def test_attractor_starts_are_seeded_and_carry_the_history():
    plant = MackeyGlass()
    a = attractor_starts(plant, 3, seed=4, transient=100.0, span=300.0)
    b = attractor_starts(plant, 3, seed=4, transient=100.0, span=300.0)
    c = attractor_starts(plant, 3, seed=5, transient=100.0, span=300.0)
    assert [s.t for s in a] == [s.t for s in b] and [s.t for s in a] != [s.t for s in c]
    for s, r in zip(a, b):
        np.testing.assert_array_equal(s.hx, r.hx)
    assert a[0].hx.shape == (171, 1)  # tau / h + 1 samples of history
    assert np.ptp(a[0].hx) > 0.1  # a genuine (non-constant) history on the attractor
    assert all(100.0 <= s.t <= 400.0 for s in a)


def test_perturbed_plants():
    lor = Lorenz63()
    assert perturbed(lor, "rho", 1.1).params.rho == pytest.approx(30.8)
    mg = MackeyGlass()
    assert perturbed(mg, "tau", 0.8).delay == pytest.approx(13.6)
    with pytest.raises(ConfigError, match="tau"):
        perturbed(lor, "tau", 1.1)
    with pytest.raises(ConfigError, match="parameter 'gamma2'"):
        perturbed(mg, "gamma2", 1.1)


def test_nominal_comparison_rows_and_report(tmp_path):
    task = _quick()
    result = compare(task, controllers=["lqr", "pyragas", "lqr-delay-free"], n_starts=2, studies=())
    rows = {r["controller"]: r for r in result.rows}
    assert set(rows) == {"lqr", "pyragas", "lqr-delay-free"}
    for r in rows.values():
        assert REQUIRED <= set(r.to_json())
    lqr = rows["lqr"]
    assert lqr["starts"] == 2 and lqr["successes"] == 2
    assert lqr["final_error"] < 1e-6 and lqr["window"] == [4.0, 6.0]
    assert lqr["needs"] == "linearisation" and lqr["design_seconds"] > 0
    assert 0 < lqr["step_seconds_median"] <= lqr["step_seconds_p95"]
    assert lqr["step_calls"] == 2 * 600  # every sample of both runs
    assert rows["pyragas"]["needs"] == "nothing"
    assert rows["lqr-delay-free"]["starts"] == 0 and "no delay" in rows["lqr-delay-free"]["note"]
    paths = write_report(result, tmp_path)
    data = json.loads((tmp_path / "compare.json").read_text())
    assert data["task"] == "lorenz-uss" and [r["controller"] for r in data["rows"]] == [
        "lqr", "pyragas", "lqr-delay-free"]
    assert REQUIRED <= set(data["rows"][0])
    md = (tmp_path / "compare.md").read_text()
    assert "| lqr: LQR" in md and "[4, 6]" in md and "error.png" in md
    assert "<table>" in (tmp_path / "compare.html").read_text()
    for name in ("trajectories.png", "error.png", "effort.png"):
        assert (tmp_path / name).stat().st_size > 1000
    assert len(paths["figures"]) == 3


class _Terminal:
    """A stand-in for a terminal's stderr: what tqdm writes, kept."""

    def __init__(self):
        self.text = ""

    def write(self, s):
        self.text += s

    def flush(self):
        pass

    def isatty(self):
        return True


def test_progress_bar_counts_every_row_on_a_terminal(monkeypatch):
    term = _Terminal()
    monkeypatch.setattr("sys.stderr", term)
    monkeypatch.setenv("COLUMNS", "120")
    task = _quick(duration=1.0, window=0.5, noise_levels=(0.01, 0.1, 0.2))
    compare(task, controllers=["lqr", "etdas"], n_starts=1, studies=("noise",), progress=True)
    # 2 nominal rows + 3 noise settings x 2 controllers = 8 rows, the last phase named
    assert "desn compare lorenz-uss" in term.text and "8/8" in term.text
    assert "noise sigma_y = 0.2" in term.text
    quiet = _Terminal()
    monkeypatch.setattr("sys.stderr", quiet)
    compare(task, controllers=["lqr"], n_starts=1, studies=(), progress=False)
    assert quiet.text == ""


def test_comparison_is_deterministic():
    task = _quick(duration=2.0, window=1.0)
    a = compare(task, controllers=["lqr", "etdas"], n_starts=2, seeds=[3], studies=())
    b = compare(task, controllers=["lqr", "etdas"], n_starts=2, seeds=[3], studies=())
    for ra, rb in zip(a.rows, b.rows):
        for key in ("final_error", "mean_error", "control_rms", "control_max", "successes"):
            assert ra[key] == rb[key]


def test_robustness_studies_degrade_the_model_based_design_and_refuse_a_low_bound():
    task = _quick(mismatch=(("rho", 1.2), ("sigma", 1.2)), noise_levels=(0.01, 0.1, 1.0), bounds=(5.0,))
    result = compare(task, controllers=["lqr"], n_starts=1, studies=("mismatch", "noise", "bounds"))
    rob = {(r["study"], r["setting"]): r for r in result.robustness}
    # designed at the nominal C+, which is no steady state when rho is off: an offset remains
    assert rob[("mismatch", "rho x1.2")]["mean_error"] > 1.0
    assert rob[("mismatch", "sigma x1.2")]["mean_error"] < 1e-3  # C+ does not depend on sigma
    noise = [rob[("noise", f"sigma_y = {s:g}")]["mean_error"] for s in (0.01, 0.1, 1.0)]
    assert noise[0] < noise[1] < noise[2]
    assert rob[("bounds", "|v| <= 5")]["successes"] == 1  # saturated LQR still stabilises C+
    ell = compare(_quick("lorenz-ellipse", bounds=(10.0,)), controllers=["lqr"], n_starts=1,
                  studies=("bounds",))
    (row,) = ell.robustness
    assert row["successes"] is None and row["note"].startswith("infeasible:") and "feed-forward" in row["note"]


def test_bad_options_fail_before_any_run():
    with pytest.raises(ConfigError, match="horizon"):
        CompareOptions(horizon=0)
    with pytest.raises(ConfigError, match="symmetric"):
        compare("lorenz-uss", controllers=["lqr"], options=CompareOptions(Q=np.array([[1, 1, 0], [0, 1, 0], [0, 0, 1.0]])),
                studies=())
    with pytest.raises(ConfigError, match="unknown controller"):
        compare("lorenz-uss", controllers=["lqr-x"], studies=())
    with pytest.raises(ConfigError, match="unknown experiment"):
        compare("van-der-pol", studies=())
    with pytest.raises(ConfigError, match="study"):
        compare("lorenz-uss", controllers=["lqr"], studies=("wind",))


@pytest.mark.parametrize("argv, words", [
    (["lorenz-uss", "--Q", "1,0,0;1,1,0;0,0,1"], ["Q", "symmetric"]),
    (["lorenz-uss", "--R", "0"], ["R", "positive definite"]),
    (["lorenz-uss", "--R", "1,-1,1"], ["R", "positive definite"]),
    (["lorenz-uss", "--horizon", "0"], ["horizon"]),
    (["lorenz-ellipse", "--controllers", "nmpc", "--v-max", "10"], ["v_max = 10", "feed-forward"]),
    (["lorenz-uss", "--controllers", "lqr-x"], ["lqr-x", "did you mean"]),
    (["mackey", "--controllers", "lqr"], ["unknown experiment"]),
    (["lorenz-uss", "--studies", "wind"], ["wind"]),
    (["lorenz-uss", "--Q", "one"], ["--Q"]),
])
def test_cli_bad_input_is_one_line_and_exit_2(argv, words, capsys, tmp_path):
    code = compare_main(argv + ["--out", str(tmp_path), "--studies"] if "--studies" not in argv
                        else argv + ["--out", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("desn compare: error:"), err
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0]
    assert not (tmp_path / "compare.json").exists()


def test_cli_writes_the_report(tmp_path, capsys):
    code = compare_main(["lorenz-uss", "--controllers", "lqr", "etdas", "--starts", "1", "--studies",
                         "--out", str(tmp_path), "--quiet", "--no-figures"])
    assert code == 0
    data = json.loads((tmp_path / "compare.json").read_text())
    assert [r["controller"] for r in data["rows"]] == ["lqr", "etdas"]
    assert data["rows"][0]["successes"] == 1
    assert "lqr" in capsys.readouterr().out


def test_the_lead_cli_knows_compare():
    import toolkit.cli as cli

    parser = cli.build_parser()
    args = parser.parse_args(["compare", "lorenz-uss", "--controllers", "lqr"])
    assert args.func.__name__ == "main_compare"


def test_every_registered_controller_is_described():
    for name, spec in CONTROLLERS.items():
        assert spec.name == name and spec.label


def test_desn_rows_of_the_experiment():
    """The deep ESN engages itself (layer 1 first, the rest near the target) and holds the
    USS from the attractor; its first layer alone holds the plant near it, with an offset."""
    task = _quick(duration=15.0, window=3.0)
    result = compare(task, controllers=["desn", "desn-layer1", "desn-all"], n_starts=1, studies=())
    rows = {r["controller"]: r for r in result.rows}
    for r in rows.values():
        assert r["needs"] == "data only" and r["design_seconds"] > 0 and r["step_seconds_median"] > 0
    assert rows["desn-layer1"]["mean_error"] < 1.0
    assert rows["desn"]["mean_error"] < 0.05
    # one training serves the three rows
    assert rows["desn"]["design_seconds"] == rows["desn-all"]["design_seconds"]
    # the step is timed through the compiled single step: 4 layers of 4 N^2 + 2 m N + l N
    # multiply-accumulates (N = 50, m = l = 3), one step per plant step h
    assert rows["desn"]["step_path"] == "numba single step" and rows["desn"]["step_dt"] == 1e-3
    assert rows["desn"]["step_macs"] == 4 * (4 * 50 ** 2 + 6 * 50 + 3 * 50)
    assert rows["desn"]["step_seconds_median"] < rows["desn"]["step_python_seconds_median"]


# -- the must-show figures (minutes: pytest -m slow) -------------------------------------


@pytest.mark.slow
def test_must_show_lorenz_uss_from_the_attractor():
    """LQR (Q = I, R = 0.1 I), NMPC (|v| <= 50) and linear MPC succeed from every start;
    with |v| <= 10 NMPC still does."""
    result = compare("lorenz-uss", controllers=["lqr", "nmpc", "linear-mpc"], n_starts=5,
                     studies=("bounds",))
    rows = {r["controller"]: r for r in result.rows}
    for name in ("lqr", "nmpc", "linear-mpc"):
        assert rows[name]["successes"] == rows[name]["starts"] == 5, rows[name]
        assert rows[name]["final_error"] < 1e-10
        assert rows[name]["step_seconds_median"] > 0
    tight = next(r for r in result.robustness if r["controller"] == "nmpc" and r["setting"] == "|v| <= 10")
    assert tight["successes"] == 5 and tight["control_max"] <= 10 + 1e-9


@pytest.mark.slow
def test_must_show_mackey_glass_method_of_steps_against_the_delay_free_design():
    result = compare("mg-uss", controllers=["lqr", "lqr-delay-free"], n_starts=3, studies=())
    rows = {r["controller"]: r for r in result.rows}
    assert get_task("mg-uss").design["R"] >= 100
    assert rows["lqr"]["successes"] == 3 and rows["lqr"]["final_error"] < 1e-4
    assert rows["lqr-delay-free"]["successes"] == 0 and rows["lqr-delay-free"]["mean_error"] > 0.05


@pytest.mark.slow
def test_must_show_model_mismatch_table():
    exp = get_experiment("lorenz-uss")
    task = exp.replace(compare=exp.compare.replace(mismatch=(("rho", 1.1), ("sigma", 0.8))))
    result = compare(task, controllers=["lqr", "nmpc", "desn"], n_starts=2, studies=("mismatch",))
    rob = {(r["controller"], r["setting"]): r for r in result.robustness}
    # the model-based designs keep an offset where the target is no steady state of the true plant
    assert rob[("lqr", "rho x1.1")]["mean_error"] > 1.0
    assert rob[("nmpc", "rho x1.1")]["mean_error"] > 1.0
    # the dESN, trained on the plant as it is, does not
    assert rob[("desn", "rho x1.1")]["mean_error"] < 0.1


# -- issue 12: observers on a partly seen plant, the margin column ----------------------


def test_lorenz_partial_lqg_and_ekf_nmpc_hold_the_uss_from_five_starts():
    """x1, x2 measured, v2 actuated: LQG and EKF-NMPC (outputs only) hold the USS from
    5 of 5 attractor starts (seed 0); the full-state designs do not apply."""
    result = compare("lorenz-partial", controllers=["lqr", "lqg", "ekf-nmpc"], n_starts=5, studies=())
    rows = {r.controller: r for r in result.rows}
    assert rows["lqr"].starts == 0 and "every state measured" in rows["lqr"].note
    for name in ("lqg", "ekf-nmpc"):
        assert rows[name].successes == 5, rows[name]
        assert rows[name].final_error_max < 1e-6  # measured 1e-13 (noise-free)


@pytest.mark.parametrize("name, controllers", [
    ("lorenz-uss", ["lqr", "nmpc", "linear-mpc", "desn-layer1", "etdas", "ngrc"]),
    ("lorenz-partial", ["lqg", "ekf-nmpc", "lqr-oracle", "nmpc-oracle", "desn"]),
    ("mg-uss", ["lqr"]),
])
def test_the_margin_column_agrees_with_simulation(name, controllers):
    """Every row with a margin: stable (abscissa < 0, radius < 1) exactly when a small
    perturbation of its equilibrium shrinks in simulation; the others say why not."""
    result = compare(_quick(name, duration=4.0, window=1.0) if name != "mg-uss" else name,
                     controllers=controllers, n_starts=1, studies=())
    _margins_agree(result)


def _margins_agree(result, every_row=False):
    """Each row with a margin agrees with its simulation check by the check's factor
    (``toolkit.analysis.agrees``: growth below 1e-2 where stable, above 1e2 where not, over
    a horizon that moves the slowest mode by 1e4); the others say why they have none."""
    for r in result.rows:
        if r.starts == 0:
            continue
        if r.margin is None:
            assert not every_row, (r.controller, r.margin_note)
            assert r.margin_note, r.controller  # e.g. a delay plant
            continue
        stable = r.margin < 0 if r.margin_kind == "continuous" else r.margin < 1
        assert r.margin_agrees is True, (r.controller, r.margin, r.margin_growth, r.margin_horizon)
        assert stable == (r.margin_growth < 1), (r.controller, r.margin, r.margin_growth)


def _quick_circuit(**changes):
    exp = get_experiment("circuit-uss")
    return exp.replace(compare=exp.compare.replace(**{"duration": 256e-6, "window": 128e-6, **changes}))


def test_the_circuit_uss_margin_column_agrees_with_simulation():
    """circuit-uss (V1, V2 measured, v1 actuated): the sampled rows get a margin and agree
    with the simulation check, on both sides: ETDAS with its designed gain is stable there,
    the same feedback with the wrong sign (-1e-3 A/V) unstable."""
    result = compare(_quick_circuit(), controllers=["lqg", "ngrc", "etdas", "lqr-oracle"], n_starts=1,
                     studies=())
    _margins_agree(result, every_row=True)
    rows = {r.controller: r for r in result.rows}
    assert rows["etdas"].margin < 1 and rows["lqg"].margin < 1
    task = _quick_circuit()
    wrong = dict(task.compare.design, etdas=dict(task.compare.design["etdas"], K=[[-1e-3, 0.0]]))
    bad = compare(task.replace(compare=task.compare.replace(design=wrong)), controllers=["etdas"], n_starts=1,
                  studies=())
    _margins_agree(bad, every_row=True)
    assert bad.rows[0].margin > 1


@pytest.mark.slow
def test_every_circuit_uss_row_has_a_margin_that_agrees_with_simulation():
    """Every row of circuit-uss in float (dESN, its layer 1, NG-RC, LQG, EKF-NMPC, ETDAS,
    the oracles): a margin, and it agrees with the simulation check."""
    result = compare("circuit-uss", n_starts=1, studies=())
    assert {r.controller for r in result.rows} >= {"desn", "desn-layer1", "ngrc", "lqg", "ekf-nmpc", "etdas",
                                                     "lqr-oracle", "nmpc-oracle"}
    _margins_agree(result, every_row=True)
