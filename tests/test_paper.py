"""The paper study (`quadsmc paper`): every output, the claim rules, the HTML report."""

import html
import math
import re
from html.parser import HTMLParser

import pandas as pd
import pytest
from click.testing import CliRunner

from quadsmc.studies import paper, paper_setup
from quadsmc.cli import cli
from quadsmc.report.claims import (ATTITUDE_PAIRINGS, POSITION_PAIRINGS, PROPOSED, VERDICTS,
                                   ClaimRules, evaluate_claims)

FIGS = ("fig2", "fig3", "fig4", "fig5", "fig6", "fig7", "trajectory3d")


# -- the whole command ------------------------------------------------------------------------

@pytest.fixture(scope="module")
def quick_out(tmp_path_factory):
    import quadsmc.studies.ablation as ablation

    out = tmp_path_factory.mktemp("paper") / "paper-out"
    real = ablation.run_ablation

    def small(**kw):  # the CLI's ablation, on one law, two variants and a short run
        kw.update(scenarios=["paper-shaped"], laws=("nn-pd-smc",), variants=("published", "frozen"),
                  duration=2.5)
        return real(**kw)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(ablation, "run_ablation", small)
        r = CliRunner().invoke(cli, ["paper", "--quick", "--ablation", "--theory", "--out",
                                     str(out)])
    assert r.exit_code == 0, r.output
    return out, r.output


def test_quick_run_writes_every_file(quick_out):
    out, _ = quick_out
    for name in ("claims.md", "report.html", "metrics.csv", "theory.md", "theory.csv"):
        assert (out / name).stat().st_size > 0
    for v in paper.VARIANTS:
        d = out / v
        for f in (*FIGS, "fig8"):
            for ext in ("png", "svg"):
                assert (d / f"{f}.{ext}").stat().st_size > 1000, (d, f, ext)
        for name in ("metrics.csv", "metrics.md"):
            assert (d / name).stat().st_size > 0
        for p in paper.PAIRINGS:
            assert (d / f"{p}.nc").stat().st_size > 0


def test_ablation_flag_writes_its_files(quick_out):
    out, output = quick_out
    md = (out / "ablation.md").read_text()
    assert "the neural estimator improves tracking (NN-PD-SMC)" in md
    abl = pd.read_csv(out / "ablation.csv")
    assert set(abl["variant"]) == {"published", "frozen"}
    assert "improves tracking" in output
    import json

    listed = json.loads((out / "run.json").read_text())["files"]
    assert {"ablation.md", "ablation.csv"} <= set(listed)   # one unit with the study
    assert {"theory.md", "theory.csv", "paper-shaped/fig8.png"} <= set(listed)


def test_results_files_reload_with_their_variant(quick_out):
    from quadsmc import load_results

    out, _ = quick_out
    res = load_results(out / "paper-shaped" / "nn-bftsmc+fsmc.nc")
    assert res.controller == "nn-bftsmc+fsmc"
    assert res.meta["scenario"]["name"] == "paper-shaped"
    assert res.t[-1] == pytest.approx(paper.QUICK_DURATION)
    from quadsmc.simulation.results import METRIC_SIGNALS

    declared = res.meta["estimates"]  # with their truths, for est_* and Fig. 7
    assert set(res.signals) == ({"att_ref", "att_ref_raw", "tilt_limited"}  # ideal: no rotor signals
                                 | set(declared) | set(declared.values()))
    assert set(res.signals) <= set(METRIC_SIGNALS) | set(declared) | set(declared.values())
    import h5py

    with h5py.File(out / "paper-shaped" / "nn-bftsmc+fsmc.nc") as f:
        assert f["x"].dtype == "float32"  # the study writes single precision
        assert f.attrs["time_stride"] == 4 and "ref_dot" not in f  # STUDY_STORAGE
    assert res.t.size == round(paper.QUICK_DURATION / 0.001) // 4 + 1


def test_metrics_tables(quick_out):
    out, _ = quick_out
    m = pd.read_csv(out / "paper-literal" / "metrics.csv")
    assert list(m.columns[:5]) == ["variant", "controller", "channel", "metric", "value"]
    assert set(m["variant"]) == {"paper-literal"}
    assert set(m["controller"]) == set(paper.PAIRINGS) | set(paper.ESTIMATION_PAIRINGS)
    est = m[m["metric"].str.startswith("est_")]
    assert set(est["metric"]) == {"est_rmse", "est_nrmse", "est_r2", "est_lag"}
    assert {"F.z", "D.x", "adrc.psi", "adrc_xy.y"} <= set(est["channel"])
    allm = pd.read_csv(out / "metrics.csv")
    assert set(allm["variant"]) == set(paper.VARIANTS)
    md = (out / "paper-shaped" / "metrics.md").read_text()
    for word in ("NN-FISMC", "FSMC", "RISE", "NN-BFTSMC", "NN-PD-SMC", "ABFTSMC", "settling x",
                 "tilt-limited", "chattering u1"):
        assert word in md


def test_claims_md_one_verdict_per_claim_and_variant(quick_out):
    out, output = quick_out
    text = (out / "claims.md").read_text()
    assert "gains: paper" in text
    for v in paper.VARIANTS:
        section = text.split(f"## {v}\n", 1)[1].split("\n## ", 1)[0]
        rows = [ln for ln in section.splitlines() if re.match(r"\| \([abcd]\) \|", ln)]
        assert [r[3] for r in rows] == ["a", "b", "c", "d"]
        for r in rows:
            assert any(f"**{v}**" in r for v in VERDICTS)
    assert "claims" in output


class _Collect(HTMLParser):
    def __init__(self):
        super().__init__()
        self.imgs, self.ids, self.links, self.svgs, self.scripts = [], set(), [], 0, []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        if tag == "img":
            self.imgs.append(a.get("src", ""))
        if tag == "svg":
            self.svgs += 1
        if tag == "script" and "src" in a:
            self.scripts.append(a["src"])
        for key in ("src", "href"):
            if key in a:
                self.links.append(a[key])


def test_report_html_is_self_contained(quick_out):
    out, _ = quick_out
    text = (out / "report.html").read_text(encoding="utf-8")
    p = _Collect()
    p.feed(text)
    pngs = [s for s in p.imgs if s.startswith("data:image/png;base64,") and len(s) > 1000]
    assert len(pngs) == len(FIGS) * len(paper.VARIANTS)
    assert not [s for s in p.links if not s.startswith("data:")], "external reference"
    assert not p.scripts
    assert "http://" not in text.replace("http://www.w3.org", "") and "https://" not in text
    assert {"provenance", "claims", *paper.VARIANTS} <= p.ids
    from quadsmc import __version__, load_scenario

    assert __version__ in text and "git commit" in text and "paper gains" in text
    for v in paper.VARIANTS:
        sc = load_scenario(v)
        assert html.escape(sc.disturbance.reading.strip().splitlines()[0]) in text
        assert html.escape(sc.description.strip().splitlines()[0]) in text


# -- gains --------------------------------------------------------------------------------------

def test_learning_gains_change_only_nn_fismc():
    gains, source = paper.gain_sources("learning")
    att = gains[PROPOSED]["attitude"]
    assert att["xi1"] == [1000.0, 1000.0, 1000.0, 3000.0] and att["xi2"] == [0.1, 10.0, 10.0, 0.1]
    assert gains["nn-bftsmc+fsmc"] == {"position": {}, "attitude": {}}
    assert source["nn-fismc"].startswith("learning set") and source["fsmc"].startswith("documented")


def test_tuned_gains_missing_file_exits_2(tmp_path, monkeypatch):
    monkeypatch.setattr(paper_setup, "_gains_dir", lambda: tmp_path)
    r = CliRunner().invoke(cli, ["paper", "--quick", "--gains", "tuned", "--out",
                                 str(tmp_path / "o")])
    assert r.exit_code == 2
    assert "missing" in r.output and ".toml" in r.output
    assert not (tmp_path / "o" / "claims.md").exists()


def test_tuned_gains_read_from_scenario_fragment(tmp_path):
    (tmp_path / "fsmc.toml").write_text("# comment\n[controller.attitude]\nlam = [1, 2, 3, 4]\n")
    gains, path = paper.tuned_gains("fsmc", "attitude", tmp_path)
    assert gains == {"lam": [1, 2, 3, 4]} and path.name == "fsmc.toml"
    for part in ("nn-bftsmc", "nn-fismc"):
        kind = "position" if part == "nn-bftsmc" else "attitude"
        (tmp_path / f"{part}.toml").write_text(f"[controller.{kind}]\n")
    per, source = paper.gain_sources("tuned", ["nn-bftsmc+fsmc"], tmp_path)
    assert per["nn-bftsmc+fsmc"]["attitude"] == {"lam": [1, 2, 3, 4]}
    assert source["fsmc"].startswith("tuned")
    with pytest.raises(ValueError, match="rise.toml is missing"):
        paper.gain_sources("tuned", ["nn-bftsmc+rise"], tmp_path)
    with pytest.raises(ValueError, match="expected one of"):
        paper.gain_sources("best", ["nn-bftsmc+rise"], tmp_path)


# -- not available --------------------------------------------------------------------------

def test_unregistered_part_is_not_available():
    why = paper.unavailable_pairings(["nope+nn-fismc", "nn-bftsmc+nn-fismc"])
    assert list(why) == ["nope+nn-fismc"] and "nope not registered" in why["nope+nn-fismc"]


@pytest.mark.slow
def test_missing_baseline_is_reported_not_substituted(tmp_path, monkeypatch):
    gone = "nn-bftsmc+rise"
    monkeypatch.setattr(paper, "unavailable_pairings",
                        lambda pairings=paper.PAIRINGS: {gone: "not available (test)"})
    study = paper.run_study(tmp_path, duration=0.3, workers=2, figures=("fig2", "trajectory3d"))
    assert gone not in set(study.metrics["controller"])
    assert not (tmp_path / "paper-shaped" / f"{gone}.nc").exists()
    a = [c for c in study.claims if c.claim == "a"]
    assert all(c.verdict != "holds" for c in a)
    assert any("not available" in c.reason for c in a) or all(c.verdict == "does not hold" for c in a)
    assert "not available (test)" in (tmp_path / "paper-shaped" / "metrics.md").read_text()
    assert (tmp_path / "paper-shaped" / "fig2.png").exists()
    assert not (tmp_path / "paper-shaped" / "fig4.png").exists()
    assert "not available" in (tmp_path / "report.html").read_text(encoding="utf-8")


# -- claim rules on synthetic metrics ---------------------------------------------------------

def _synthetic():
    """A long table in which every claim holds (with margins)."""
    rows = []

    def put(pairing, ch, metric, v):
        rows.append({"controller": pairing, "channel": ch, "metric": metric, "value": v})

    for law, p in ATTITUDE_PAIRINGS.items():
        good = law == "nn-fismc"
        for ch in ("phi", "theta"):
            put(p, ch, "sse", 0.005 if good else 0.05)
            put(p, ch, "peak_after_2s", 0.02 if good else 0.2)
            put(p, ch, "rmse", 0.01 if good else 0.08)
        put(p, "z", "sse", 0.005)
        put(p, "psi", "sse", 0.004)
        put(p, "z", "rmse", 0.01)
        put(p, "psi", "rmse", 0.01)
    times = {"nn-bftsmc": (0.5, 1.0, 1.0), "nn-pd-smc": (0.8, 2.0, 2.0),
             "abftsmc": (1.0, 3.0, 3.0)}
    for law, p in POSITION_PAIRINGS.items():
        rise, settle, itae = times[law]
        for ch in ("x", "y"):
            put(p, ch, "rise_time", rise)
            put(p, ch, "settling_time", settle)
            put(p, ch, "itae", itae)
    for p in dict.fromkeys([*ATTITUDE_PAIRINGS.values(), *POSITION_PAIRINGS.values()]):
        put(p, "all", "diverged", 0.0)
        put(p, "all", "diverged_at", math.nan)
    return pd.DataFrame(rows)


def _set(m, pairing, ch, metric, v):
    m = m.copy()
    m.loc[(m.controller == pairing) & (m.channel == ch) & (m.metric == metric), "value"] = v
    return m


def _verdicts(m):
    return {c.claim: c.verdict for c in evaluate_claims(m, "v")}


def test_all_claims_hold_on_the_synthetic_table():
    assert _verdicts(_synthetic()) == dict.fromkeys("abcd", "holds")


def test_claim_a_flips():
    m = _synthetic()
    fs = ATTITUDE_PAIRINGS["fsmc"]
    # FSMC's roll settles as well as NN-FISMC's: (a) does not hold.
    m1 = _set(_set(m, fs, "phi", "sse", 0.006), fs, "phi", "peak_after_2s", 0.03)
    assert _verdicts(m1)["a"] == "does not hold"
    # Only one of the two measures above the ratio still counts as not settling.
    assert _verdicts(_set(m, fs, "phi", "sse", 0.006))["a"] == "holds"
    # RISE's altitude does not track closely.
    assert _verdicts(_set(m, ATTITUDE_PAIRINGS["rise"], "z", "rmse", 0.2))["a"] == "does not hold"
    # The threshold is the rule's field.
    assert {c.claim: c.verdict for c in evaluate_claims(m, "v", ClaimRules(fail_ratio=20))}["a"] \
        == "does not hold"


def test_claim_b_flips_on_the_tolerance():
    m = _synthetic()
    nn = ATTITUDE_PAIRINGS["nn-fismc"]
    assert _verdicts(_set(m, nn, "theta", "sse", 0.02))["b"] == "does not hold"
    assert _verdicts(_set(m, nn, "z", "sse", 0.019))["b"] == "holds"
    assert _verdicts(_set(m, nn, "z", "sse", 0.021))["b"] == "does not hold"


def test_claim_c_and_d_flip():
    m = _synthetic()
    pd_, ab, bft = (POSITION_PAIRINGS[k] for k in ("nn-pd-smc", "abftsmc", "nn-bftsmc"))
    assert _verdicts(_set(m, pd_, "x", "rise_time", 1.1))["c"] == "does not hold"
    assert _verdicts(_set(m, bft, "y", "settling_time", 2.5))["c"] == "does not hold"
    # A law that never settles is not faster, even against another that never settles.
    m2 = _set(_set(m, bft, "x", "settling_time", math.inf), pd_, "x", "settling_time", math.inf)
    assert _verdicts(m2)["c"] == "does not hold"
    assert _verdicts(_set(m, bft, "y", "itae", 2.5))["d"] == "does not hold"
    assert _verdicts(_set(m, bft, "y", "itae", 2.5))["c"] == "holds"


def test_missing_or_diverged_inputs_are_not_decidable():
    m = _synthetic()
    no_rise = m[m.controller != ATTITUDE_PAIRINGS["rise"]]
    claims = {c.claim: c for c in evaluate_claims(no_rise, "v")}
    assert claims["a"].verdict == "not decidable"
    assert "nn-bftsmc+rise: not available" in claims["a"].reason
    assert claims["b"].verdict == "holds"
    ab = POSITION_PAIRINGS["abftsmc"]
    div = _set(_set(m, ab, "all", "diverged", 1.0), ab, "all", "diverged_at", 3.5)
    claims = {c.claim: c for c in evaluate_claims(div, "v")}
    assert claims["c"].verdict == claims["d"].verdict == "not decidable"
    assert "diverged at t = 3.5 s" in claims["c"].reason
    # NaN metric (e.g. a run shorter than 2 s has no peak after 2 s)
    nan = _set(m, ATTITUDE_PAIRINGS["nn-fismc"], "phi", "peak_after_2s", math.nan)
    assert _verdicts(nan)["a"] == "not decidable"
    # Three-valued: a decided failure wins over a missing input.
    failed = _set(no_rise, ATTITUDE_PAIRINGS["fsmc"], "z", "rmse", 0.2)
    assert _verdicts(failed)["a"] == "does not hold"


def test_claims_filter_on_variant_column():
    m = _synthetic()
    both = pd.concat([m.assign(variant="good"),
                      _set(m, POSITION_PAIRINGS["nn-bftsmc"], "x", "itae", 9.0).assign(variant="bad")])
    assert {c.claim: c.verdict for c in evaluate_claims(both, "good")}["d"] == "holds"
    assert {c.claim: c.verdict for c in evaluate_claims(both, "bad")}["d"] == "does not hold"


def test_claims_read_the_written_errors_unless_told_to_read_the_filtered_set():
    m = _synthetic()
    nn = ATTITUDE_PAIRINGS["nn-fismc"]
    filtered = m[m.metric.isin(["sse", "peak_after_2s", "rmse", "itae"])].copy()
    filtered["metric"] = filtered["metric"] + "_filtered"
    both = pd.concat([m, filtered], ignore_index=True)
    # Against the raw command NN-FISMC's roll is 3° off; against the filtered one it is held.
    both = _set(both, nn, "phi", "sse", 0.05)
    assert _verdicts(both)["b"] == "does not hold"
    res = {c.claim: c for c in evaluate_claims(both, "v", ClaimRules(errors="filtered"))}
    assert res["b"].verdict == "holds"
    assert "filtered" in res["b"].rule
    assert "as written" in evaluate_claims(both, "v")[1].rule
    with pytest.raises(ValueError, match="errors"):
        evaluate_claims(both, "v", ClaimRules(errors="raw"))
