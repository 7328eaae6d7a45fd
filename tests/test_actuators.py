"""Real actuators: representative acceptance cells (the whole table is ``quadsmc actuators``,
docs/actuators.md), the auto-gain rule, wind drag and bad input."""

import math
import subprocess
import sys

import numpy as np
import pytest

import quadsmc
from quadsmc.studies.actuators import MAX_GUST_RATIO, MAX_SATURATED, MAX_SETTLING, PAPER_PAIR, fly
from quadsmc.controllers.gain_rule import AUTO_RULES, auto_gains
from quadsmc.model.autogains import loop_bandwidths
from quadsmc.controllers import registered
from quadsmc.model.vehicles import preset


def test_paper_pair_settles_prefiltered_step_on_rotors():
    c = fly("step-1m-prefiltered", PAPER_PAIR)
    assert not c.diverged and c.saturated < MAX_SATURATED
    assert c.settling <= MAX_SETTLING                 # measured 2.84 s (2.65 s, earlier NN-FISMC map)


def test_paper_pair_in_gusts_within_ratio_of_se3():
    pair = fly("hover-gusts", PAPER_PAIR, duration=6.0)
    se3 = fly("hover-gusts", "se3", duration=6.0)
    assert not pair.diverged and not se3.diverged
    assert pair.saturated < MAX_SATURATED and se3.saturated < MAX_SATURATED
    assert pair.pos_rmse <= MAX_GUST_RATIO * se3.pos_rmse   # measured 0.62 x over 10 s


@pytest.mark.parametrize("name", ["nn-bftsmc+rise", "pid", "se3"])
def test_baselines_fly_paper_rotors_without_divergence(name):
    c = fly("paper-rotors", name, duration=4.0)
    assert not c.diverged and c.saturated < MAX_SATURATED


@pytest.mark.rotorpy
def test_paper_pair_settles_on_rotorpy_hummingbird():
    pytest.importorskip("rotorpy")
    c = fly("step-1m-prefiltered", PAPER_PAIR, "hummingbird", duration=3.5)
    assert not c.diverged and c.saturated < MAX_SATURATED
    assert c.settling <= MAX_SETTLING                 # measured 2.52 s over the full 6 s


def test_every_registered_controller_has_a_rule():
    assert {n for n, _, _ in registered()} == set(AUTO_RULES)
    assert all(AUTO_RULES[n][0] == kind for n, kind, _ in registered())


def test_rule_separates_loops_and_follows_the_vehicle():
    p = preset("labbadi")
    fast, slow = loop_bandwidths(p.replace(tau_m=0.0), 1e-3), loop_bandwidths(p.replace(tau_m=0.1), 1e-3)
    for bw in (fast, slow):
        assert bw.att >= 4 * bw.pos - 1e-12 and bw.z <= bw.att / 2 + 1e-12
    assert slow.att == pytest.approx(1 / (2 * 0.1)) and slow.why["att"].startswith("motor lag")
    assert slow.pos < fast.pos
    # a heavier vehicle with the same rotors has less authority: no faster loops
    heavy = loop_bandwidths(p.replace(m=2 * p.m, Ix=2 * p.Ix), 1e-3)
    assert heavy.att <= fast.att and heavy.z <= fast.z


def test_se3_auto_gains_are_the_pole_placement():
    bw = loop_bandwidths(preset("labbadi"), 1e-3)
    g = auto_gains("se3", preset("labbadi"), 1e-3)["gains"]
    assert g["kx"][0] == pytest.approx(bw.pos ** 2) and g["kv"][0] == pytest.approx(2 * bw.pos)
    # s² + kv s + kx = (s + ω)²: a double root
    assert np.roots([1, g["kv"][0], g["kx"][0]]) == pytest.approx([-bw.pos, -bw.pos], rel=1e-6)


def test_wind_drag_is_k_w_over_m():
    sc = quadsmc.scenario_from_dict({
        "name": "w", "simulation": {"duration": 0.5, "dt": 0.001},
        "vehicle": {"preset": "labbadi", "Kx": 0.3}, "initial": {"state": [0, 0, 1] + [0] * 9},
        "disturbance": {"wind": "constant:2,0,0"}, "controller": {"name": "pid"},
        "reference": {"z": 1}})
    still = sc.model_copy(update={"disturbance": sc.disturbance.model_copy(update={"wind": None})})
    a = quadsmc.simulate(sc, "pid").x[0, 20, 6]
    b = quadsmc.simulate(still, "pid").x[0, 20, 6]
    p = sc.nominal_params()
    assert a - b == pytest.approx(0.3 * 2 / p.m * 0.02, rel=0.05)  # δ_x t over the first 20 ms


def run(*args):
    return subprocess.run([sys.executable, "-m", "quadsmc.cli", *args], capture_output=True,
                          text=True, timeout=300)


@pytest.mark.parametrize("body, field", [
    ('[actuators]\nmode = "rotors"\nallocation = "best"\n', "actuators.allocation"),
    ('[actuators]\nmode = "rotors"\nomega_min = 500\nomega_max = 400\n', "omega_min"),
    ('[vehicle]\npreset = "xu-ozguner"\n[controller]\ngains = "auto"\n', "controller.gains"),
    ('[controller]\nname = "pid-pos+rise"\n[controller.attitude]\nanti_windup = "always"\n',
     "anti_windup"),
])
def test_bad_input_exits_2_naming_the_field(tmp_path, body, field):
    f = tmp_path / "sc.toml"
    f.write_text('name = "x"\n[simulation]\nduration = 0.01\ndt = 0.001\n' + body)
    r = run("simulate", str(f), "--out", str(tmp_path / "o"))
    assert r.returncode == 2, r.stderr
    assert field in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_paper_section_on_rotors(tmp_path):
    from quadsmc.studies.paper_rotors import paper_on_rotors
    sec = paper_on_rotors(tmp_path, ["nn-bftsmc+nn-fismc", "nn-bftsmc+fsmc"], duration=0.3)
    assert sec.variants == ("paper-rotors", "paper-rotors-tuned")
    assert "# On real actuators" in sec.markdown
    assert {(c.variant, c.claim) for c in sec.claims} == {
        (v, k) for v in sec.variants for k in "abcd"}
    assert (tmp_path / "paper-rotors" / "metrics.csv").stat().st_size > 0
    import h5py

    with h5py.File(tmp_path / "paper-rotors" / "nn-bftsmc+fsmc.nc") as f:  # STUDY_STORAGE
        assert f["x"].dtype == "float32" and f.attrs["time_stride"] == 4
    m = sec.metrics
    assert set(m["controller"]) == {"nn-bftsmc+nn-fismc", "nn-bftsmc+fsmc"}
    assert not m.query("metric == 'saturated_fraction'").empty   # rotors-mode metrics present


def test_rise_auto_gains_place_a_double_pole_and_the_integral_pole():
    """RISE's linear closed loop s³ + k s² + k(α1 + α2) s + k α1 α2 (k = k_s + 1) is
    (s + ω)² (s + ω/4) under the rule, on every channel."""
    bw = loop_bandwidths(preset("labbadi"), 1e-3)
    g = auto_gains("pid-pos+rise", preset("labbadi"), 1e-3)["attitude_gains"]
    for i, w in enumerate(bw.channels()):
        k, a1, a2 = g["ks"][i] + 1, g["alpha1"][i], g["alpha2"][i]
        poles = np.sort(np.roots([1, k, k * (a1 + a2), k * a1 * a2]).real)
        assert poles == pytest.approx([-w, -w, -w / 4], rel=1e-5)


@pytest.mark.parametrize("pos", ["nn-bftsmc", "abftsmc"])
def test_backstepping_auto_gains_place_the_double_pole(pos):
    """With the backstepping's −ρ term the loop is ρ̈ + (c + K) ρ̇ + (1 + cK) ρ = 0: the rule's
    c, K make it (s + ω_pos)²."""
    bw = loop_bandwidths(preset("labbadi"), 1e-3)
    g = auto_gains(f"{pos}+nn-fismc", preset("labbadi"), 1e-3)["position_gains"]
    poles = np.roots([1, g["c"] + g["K"], 1 + g["c"] * g["K"]])
    assert poles.real == pytest.approx([-bw.pos, -bw.pos], rel=1e-5)
    assert np.abs(poles.imag).max() < 1e-3 * bw.pos


def test_paper_pair_settles_raw_step_on_rotors():
    c = fly("step-1m", PAPER_PAIR)
    assert not c.diverged and c.saturated < MAX_SATURATED
    assert c.settling <= MAX_SETTLING                 # measured 2.39 s (3.13 s with c = K = ω)


@pytest.mark.rotorpy
def test_rise_flies_the_crazyflie_circle_under_the_rule():
    """Our plant with the crazyflie's parameters (72 ms lag): the rule's RISE mapping flies
    the circle unsaturated; the earlier mapping (α1 = ω, k_s + 1 = 2ω, α2 = ω/2) does not."""
    pytest.importorskip("rotorpy")
    from quadsmc.studies.actuator_diagnosis import CRAZYFLIE_ROWS, _crazyflie_case

    sim = quadsmc.simulate
    rule = sim(_crazyflie_case("circle", CRAZYFLIE_ROWS[-1][1]), log_signals=False)
    earlier = sim(_crazyflie_case("circle", CRAZYFLIE_ROWS[0][1]), log_signals=False)
    assert rule.success and not rule.diverged[0] and rule.saturated.mean() < MAX_SATURATED
    # measured: 0.0 % saturated (rule) vs 53.9 % (earlier mapping)
    assert earlier.diverged[0] or earlier.saturated.mean() > 0.2


def test_acceptance_covers_every_registered_vehicle_controller_and_law():
    from quadsmc.studies.actuators import CONTROLLERS

    parts = {p for c in CONTROLLERS for p in c.split("+")} | {"pid-pos", "pid-att"}  # pid = both
    assert {n for n, _, _ in registered()} <= parts | {"l1-se3", "se3", "learned-pid"}
    assert {n for n, k, _ in registered("vehicle")} <= set(CONTROLLERS)


def test_merged_table_round_trips_and_replaces_only_the_rerun_rows(tmp_path):
    """A table read back prints the same; merging a re-run row replaces that row alone and
    the gust line is judged again against the merged se3 row."""
    from quadsmc.studies.actuators import (Cell, acceptance_markdown, merged_acceptance,
                                           parse_acceptance, write_doc)

    def cell(ctrl, scn, rmse, sat=0.0, div=False):
        return Cell(scn, ctrl, "quadsmc", div, 1.5 if div else math.nan,
                    "tilt past 90 deg" if div else "ran to the end", sat, math.inf, rmse,
                    "att 16.1 (rotor authority), pos 2.21 (tilt limit) rad/s")

    old = [cell(PAPER_PAIR, "hover-gusts", 0.089), cell("se3", "hover-gusts", 0.144),
           cell("pid", "hover-gusts", 0.014, sat=0.0153), cell("pid", "circle", 0.2, div=True)]
    text = acceptance_markdown(old, "quadsmc actuators")
    cells, made_by = parse_acceptance(text)
    assert acceptance_markdown(cells, "quadsmc actuators", made_by) == text
    assert "diverged at 1.50 s (tilt past 90 deg)" in text
    doc = write_doc(tmp_path / "a.md", "acceptance", text)
    merged = merged_acceptance(doc, [cell("se3", "hover-gusts", 0.05)], "X --merge")
    rows = {r.split("|")[3].strip(): r for r in merged.splitlines() if "| hover-gusts |" in r}
    assert "FAIL: gust RMSE 1.78 x se3's" in rows[PAPER_PAIR]   # 0.089 / 0.05
    assert "| pid | no | 1.53 | never | 0.014 | 0.28 | pass |" in rows["pid"]  # ratio: new se3
    circle = next(r for r in text.splitlines() if "| circle |" in r)
    assert circle in merged.splitlines()                           # another scenario: as printed
    assert "3 of 4 cells" in text and "2 of 4 cells" in merged and "by `X --merge`" in merged


def test_actuators_writes_its_tables_into_its_output_folder(tmp_path):
    """Short flights of one row: the table goes to OUT/actuators.md and nowhere else."""
    r = subprocess.run([sys.executable, "-m", "quadsmc.cli", "actuators", "--part", "acceptance",
                        "--controllers", "se3", "--plant", "quadsmc", "--duration", "0.2",
                        "--out", "tables"], capture_output=True, text=True, cwd=tmp_path,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    written = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*")
                     if p.is_file())
    assert written == ["tables/actuators.md"]
    table = (tmp_path / "tables" / "actuators.md").read_text()
    assert table.count("| quadsmc |") == 5 and "`quadsmc actuators --part acceptance" in table


def test_actuators_controllers_bad_name_exits_2_naming_the_field():
    r = run("actuators", "--part", "acceptance", "--controllers", "se3,nope", "--merge")
    assert r.returncode == 2 and "--controllers 'nope'" in r.stderr
    assert "Traceback" not in r.stderr


def test_adrc_step_saturation_was_the_observer_start():
    """Started at the nominal total disturbance (z3 = −g, the law's start) ADRC flies the 1 m
    step without saturating; started at z3 = 0 (its earlier start: no gravity known) the first
    ~0.25 s saturate the rotors."""
    from quadsmc.studies.actuator_diagnosis import ADRC_ROWS, one_factor

    rows = one_factor("adrc-pos+adrc", ADRC_ROWS[:2], ("step-1m",), duration=1.0)
    (_, built), (_, zero) = rows
    assert not built.diverged and not zero.diverged
    assert built.saturated == 0.0
    assert zero.saturated > 0.1 and zero.last_saturated < 0.5


def test_nn_fismc_auto_gains_place_the_double_pole_and_the_integral_pole():
    """NN-FISMC's integer-order loop (s + η)(s² + λs + Λ') with Λ' = Λ ω^σ (Λ's weight at ω) is
    (s + ω)² (s + ω/4) under the rule, on every channel; the integral pole ω_att/4 is never
    slower than the position loop (the separation of 4). The earlier λ = η = ω,
    Λ = 0.1 ω^(2−σ) gave −ω, −0.887ω and −0.113ω."""
    for p in (preset("labbadi"), preset("labbadi").replace(tau_m=0.072)):
        bw = loop_bandwidths(p, 1e-3)
        g = auto_gains("nn-bftsmc+nn-fismc", p, 1e-3)["attitude_gains"]
        for i, w in enumerate(bw.channels()):
            lam, eta, Lam_int = g["lam"][i], g["eta"][i], g["Lam"][i] * w ** 0.2
            poles = np.sort(np.roots(np.polymul([1, eta], [1, lam, Lam_int])).real)
            assert poles == pytest.approx([-w, -w, -w / 4], rel=1e-5)
        assert bw.att / 4 >= bw.pos - 1e-12


def test_pair_crazyflie_prefiltered_tail_is_nn_fismc_integral_mode():
    """Our plant with the crazyflie's parameters: under NN-FISMC's earlier mapping the pair
    overshoots the prefiltered step by ~4 % and settles late (measured 5.39 s, 3.96 %); with
    every integrating element off the linear loop does not overshoot (3.46 s); the rule's
    mapping now overshoots less and settles sooner (3.70 s, 2.36 %)."""
    from quadsmc.studies.actuator_diagnosis import one_factor, pair_rows

    rows, base = pair_rows()
    pick = [r for r in rows if r[0].startswith(("our plant", "all three", "NN-FISMC's mapping"))]
    earlier, linear, now = (c for _, c in one_factor(PAPER_PAIR, pick, ("step-1m-prefiltered",),
                                                     vehicle="crazyflie", base=base))
    assert not (earlier.diverged or linear.diverged or now.diverged)
    assert earlier.overshoot > 3.0 and earlier.settling > 5.0
    assert linear.overshoot < 0.1
    assert now.overshoot < earlier.overshoot and now.settling < earlier.settling
