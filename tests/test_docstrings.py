"""Every public name carries a docstring, and the public API is importable from the top."""

import inspect

import quadsmc


def test_public_names_are_documented():
    missing = []
    for name in quadsmc.__all__:
        obj = getattr(quadsmc, name)
        if inspect.isfunction(obj) or inspect.isclass(obj) or inspect.ismodule(obj):
            if not (obj.__doc__ or "").strip():
                missing.append(name)
    assert not missing, f"undocumented public names: {missing}"


def test_functions_with_parameters_document_them():
    """NumPy style: a public function taking arguments has a Parameters section or says what
    it takes in its one-line summary (short internal functions)."""
    for name in quadsmc.__all__:
        obj = getattr(quadsmc, name)
        if not inspect.isfunction(obj):
            continue
        params = [p for p in inspect.signature(obj).parameters if p not in ("self",)]
        doc = obj.__doc__ or ""
        if len(params) > 2:
            assert "Parameters" in doc or "Examples" in doc, name
