"""A controller's facts are declared on its class; the tables that read them are views.

The name-keyed tables the classes' facts replaced are frozen here as they were, so every
tuning box, display name, colour and auto gain stays what it was, to the bit.
"""

import sys
import textwrap

import pytest

from quadsmc import auto_gains, loop_bandwidths, preset, registered
from quadsmc.controllers.facts import _REGISTRY, controller_facts, register
from quadsmc.controllers.gain_rule import AUTO_RULES
from quadsmc.report.claims import DISPLAY, label
from quadsmc.report.paper_figures import _PAIR_COLORS, COLORS
from quadsmc.studies.tuning import SEARCH

NAMES = [n for n, _, _ in registered()]
KIND = {n: k for n, k, _ in registered()}

#: The tuner's table of tuned gains, as it was.
OLD_SEARCH = {
    "pid-att": ("attitude", ("omega",)),
    "nn-fismc": ("attitude", ("lam", "Lam", "eta", "xi1", "xi2")),
    "fsmc": ("attitude", ("lam", "Lam", "eta", "k")),
    "rise": ("attitude", ("alpha1", "alpha2", "ks", "beta")),
    "pid-pos": ("position", ("omega",)),
    "nn-bftsmc": ("position", ("c", "h", "K", "xi3")),
    "nn-pd-smc": ("position", ("c", "K", "xi")),
    "abftsmc": ("position", ("c", "h", "K", "gamma_D")),
    "se3": ("vehicle", ("kx", "kv", "kR", "kOmega")),
    "pid": ("vehicle", ("position.omega", "attitude.omega")),
    "adrc": ("attitude", ("omega_c", "omega_o")),
    "adrc-pos": ("position", ("omega_c", "omega_o")),
    "indi": ("attitude", ("omega", "omega_f")),
    "l1-se3": ("vehicle", ("kx", "kv", "kR", "kOmega", "omega_l1")),
    "mpc": ("vehicle", ("q_pos", "q_vel", "s_input")),
    "l1-mpc": ("vehicle", ("q_pos", "q_vel", "s_input", "omega_l1")),
    "geo-a": ("vehicle", ("kx", "kv", "kR", "kOmega", "gamma_x", "gamma_R")),
    "mpc-pos": ("position", ("q_pos", "q_vel")),
}
#: The report's display names and the figures' colours, as they were.
OLD_DISPLAY = {"nn-fismc": "NN-FISMC", "fsmc": "FSMC", "rise": "RISE", "nn-bftsmc": "NN-BFTSMC",
               "nn-pd-smc": "NN-PD-SMC", "abftsmc": "ABFTSMC"}
OLD_COLORS = {"nn-fismc": "#d62728", "fsmc": "#1f77b4", "rise": "#2ca02c",
              "nn-bftsmc": "#d62728", "nn-pd-smc": "#9467bd", "abftsmc": "#ff7f0e"}
OLD_PAIR_COLORS = {"nn-bftsmc+nn-fismc": "#d62728", "nn-bftsmc+fsmc": "#1f77b4",
                   "nn-bftsmc+rise": "#2ca02c", "nn-pd-smc+nn-fismc": "#9467bd",
                   "abftsmc+nn-fismc": "#ff7f0e"}

#: Auto gains the old rule table gave on labbadi with a 20 ms motor lag, dt_c = 1 ms, 45° tilt
#: (ω_pos = 2.2147, ω_z = 4.4294, ω_att = 16.1017, ω_ψ = 3.0594 rad/s).
W_POS, W = 2.21472345903501, [4.42944691807002, 16.101685803489204, 16.101685803489204,
                              3.0593730280794333]
OLD_AUTO = {
    "pid-pos": {"omega": W_POS},
    "nn-bftsmc": {"c": 1.2147234590350098, "K": 3.21472345903501},
    "nn-pd-smc": {"c": W_POS, "K": W_POS},
    "adrc-pos": {"omega_c": W_POS, "omega_o": 8.85889383614004},
    "mpc-pos": {"q_pos": 24.059024999999988, "q_vel": 9.809999999999997,
                "omega_d": 8.85889383614004},
    "nn-fismc": {"lam": [5.536808647587525, 20.127107254361505, 20.127107254361505,
                         3.8242162850992916], "eta": W,
                 "Lam": [3.6422446278732843, 37.1799186215114, 37.1799186215114,
                         1.8710198243298113], "feedforward": "nominal"},
    "fsmc": {"lam": W, "eta": W, "Lam": [0.32891191114761287, 0.92362797474174,
                                         0.92362797474174, 0.24462787730130076]},
    "rise": {"alpha1": [1.4764823060233399, 5.367228601163068, 5.367228601163068,
                        1.019791009359811],
             "ks": [8.966255565657544, 35.22879305785071, 35.22879305785071, 5.883589313178725],
             "alpha2": [1.4764823060233399, 5.367228601163068, 5.367228601163068,
                        1.019791009359811]},
    "se3": {"kx": [4.9049999999999985, 4.9049999999999985, 19.619999999999994],
            "kv": [4.42944691807002, 4.42944691807002, 8.85889383614004],
            "kR": [259.2642857142858, 259.2642857142858, 9.359763324939921],
            "kOmega": [32.20337160697841, 32.20337160697841, 6.118746056158867]},
    "mpc": {},
    "pid": {"position": {"omega": W_POS}, "attitude": {"omega": W}},
    "learned-pid": {"position": {"omega": W_POS}, "attitude": {"omega": W}},
}
P = preset("labbadi").replace(tau_m=0.02)


def _auto(name):
    """The auto gains of a registered name, a half flown with a PID partner."""
    kind = KIND[name]
    if kind == "position":
        return auto_gains(f"{name}+pid-att", P, 1e-3)["position_gains"]
    if kind == "attitude":
        return auto_gains(f"pid-pos+{name}", P, 1e-3)["attitude_gains"]
    return auto_gains(name, P, 1e-3)["gains"]


@pytest.mark.parametrize("name", NAMES)
def test_every_registered_controller_declares_its_facts_on_its_class(name):
    factory = _REGISTRY[name].factory
    own = vars(factory)   # declared here, not inherited from a parent law
    assert "auto_rule" in own and "tunable" in own, name
    facts = controller_facts(name)
    assert facts.kind == KIND[name]
    assert facts.display_name == OLD_DISPLAY.get(name, name)
    assert ("display_name" in own) == (name in OLD_DISPLAY)
    assert facts.color == OLD_COLORS.get(name)
    if isinstance(factory, type):
        assert factory.name == name and factory.kind == KIND[name]


def test_the_views_hold_the_tables_they_replaced():
    assert dict(SEARCH) == OLD_SEARCH and "learned-pid" not in SEARCH
    assert {n: DISPLAY.get(n, n) for n in NAMES} == {n: OLD_DISPLAY.get(n, n) for n in NAMES}
    assert dict(COLORS) == OLD_COLORS
    assert _PAIR_COLORS == OLD_PAIR_COLORS
    assert label("nn-bftsmc+se3") == "NN-BFTSMC + se3"
    assert {n: k for n, (k, _) in AUTO_RULES.items()} == KIND


@pytest.mark.parametrize("name", sorted(OLD_AUTO))
def test_auto_gains_are_the_old_rules_to_the_bit(name):
    assert _auto(name) == OLD_AUTO[name]


@pytest.mark.parametrize("name", NAMES)
def test_auto_gains_apply_the_class_rule(name):
    assert _auto(name) == controller_facts(name).auto_rule(loop_bandwidths(P, 1e-3))


def test_a_user_class_has_the_defaults_and_its_own_facts(tmp_path, monkeypatch):
    (tmp_path / "factsmod.py").write_text(textwrap.dedent("""
        from quadsmc.controllers import PositionController

        class Plain(PositionController):
            name = "plain"

        class Ruled(PositionController):
            name = "ruled"
            auto_rule = staticmethod(lambda bw: {"c": 2 * bw.pos})
            tunable = ("c",)
            display_name = "Ruled law"
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "factsmod", raising=False)
    plain = auto_gains("factsmod:Plain+nn-fismc", P, 1e-3)
    assert plain["position_gains"] == {} and plain["attitude_gains"] == OLD_AUTO["nn-fismc"]
    assert auto_gains("factsmod:Ruled+nn-fismc", P, 1e-3)["position_gains"] == {"c": 2 * W_POS}
    assert auto_gains("factsmod:Missing+nn-fismc", P, 1e-3)["position_gains"] == {}
    assert label("factsmod:Ruled+nn-fismc") == "factsmod:Ruled + NN-FISMC"  # never imported
    from factsmod import Plain, Ruled

    try:
        register("plain", "position")(Plain)
        register("ruled", "position")(Ruled)
        assert DISPLAY["plain"] == "plain" and "plain" not in SEARCH and "plain" not in COLORS
        assert DISPLAY["ruled"] == "Ruled law" and SEARCH["ruled"] == ("position", ("c",))
        assert auto_gains("ruled+nn-fismc", P, 1e-3)["position_gains"] == {"c": 2 * W_POS}
    finally:
        _REGISTRY.pop("plain", None)
        _REGISTRY.pop("ruled", None)


def test_register_checks_the_kind_of_a_class():
    from quadsmc.controllers import PIDAttitude

    with pytest.raises(ValueError, match="PIDAttitude implements the attitude contract"):
        register("wrong", "position")(PIDAttitude)
    assert "wrong" not in _REGISTRY
