"""Every law and pairing, compiled = Python to the last bit, in every mode of our plant."""

import pytest

from compiled_cases import MODES, _assert_identical, _both, _has_form, _matrix_controllers


@pytest.mark.parametrize("mode", list(MODES))
@pytest.mark.parametrize("controller", _matrix_controllers())
def test_every_law_compiled_equals_python(monkeypatch, controller, mode):
    sc = MODES[mode]()
    if mode == "multirate" and "+" not in controller and controller != "pid":
        pytest.skip("a whole-vehicle law has no position half to run slower")
    if not _has_form(controller, sc):
        pytest.skip(f"{controller} has no compiled form (it flies the Python loop)")
    a, b = _both(monkeypatch, sc, controller, batch=2, log_signals=True)
    _assert_identical(a, b)


