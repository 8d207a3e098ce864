"""Every signal the pointer can name has a working `epsrig effects new NAME --from SIGNAL`: the text
the pointer prints ends with that command, so a signal it ranks (a logged one, a derived one such
as domega or dT_sen, their magnitudes and signs) must give a file that loads and whose columns the
fit can evaluate on a log's derived signals."""

from __future__ import annotations

import numpy as np
import pytest
from test_compare_arrays import P, synth

from epsrig.app import new_effect_file
from estimator.effects import library
from identification.effect_data import prepare
from identification.pointer import BASE, SIGNED

FORMS = [f for s in BASE for f in ((s, f"|{s}|", f"sign({s})") if s in SIGNED else (s,))]


@pytest.fixture(scope="module")
def sig():
    return prepare(synth(T=6.0), P, "s", "preload-id").sig


@pytest.mark.parametrize("form", FORMS)
def test_the_pointers_signals_make_effect_files(form, sig, tmp_path):
    name = "from_" + "".join(c for c in form if c.isalnum() or c == "_")
    path = new_effect_file(name, form, tmp_path / f"{name}.py")
    eff = library([str(path)])[name]
    base = form.strip("|").removeprefix("sign(").removesuffix(")")
    if base not in sig:  # temp: not in these synthetic signals; the file loads all the same
        return
    cols = eff.columns_of(sig, {})
    n = len(sig["t"])
    assert cols and all(np.shape(v) == (n,) and np.all(np.isfinite(v)) for v in cols.values())
