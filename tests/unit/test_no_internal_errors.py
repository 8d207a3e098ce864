"""No input makes a command fail with an internal error.

Every analysis command is fed generated bad inputs: empty, random and truncated logs, logs missing
signals or with too few samples, params files that are not TOML or have a value of the wrong type,
effect files that raise on import or whose functions raise, and files to import that are not what
their suffix says. Each must exit non-zero (never 70, the internal-error code) with exactly one
error line on stderr that names the bad file, and no traceback; a truncated log may also be read
as far as it goes (exit 0, with the truncation note). The CLI runs in-process for speed.
"""

from __future__ import annotations

import contextlib
import functools
import io
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_compare_arrays import synth
from test_ident_arrays import synth_preload_log

from epsrig.cli import main
from epsrig.config import config_path
from epsrig.log import LogWriter

EPS = config_path("eps.toml")
SIGNALS = ["T_sen", "T_em", "omega_rot", "phi_rot", "F_r", "x_r"]
SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow],
                    database=None)

# (command, argv builder); LOG, PARAMS, EFFECT and OUT are replaced by the files of the example
ANALYSES = {
    "info": ["info", "LOG"],
    "info --json": ["info", "LOG", "--json"],
    "export": ["export", "LOG", "--out", "OUT/x.csv"],
    "fit friction": ["fit", "friction", "LOG", "--params", "PARAMS", "--out", "OUT/p.toml"],
    "fit friction --with stribeck": ["fit", "friction", "LOG", "--with", "stribeck", "--params", "PARAMS"],
    "fit friction --with backlash": ["fit", "friction", "LOG", "--with", "backlash", "--json"],
    "fit friction --with rotor_angle_ripple": ["fit", "friction", "LOG", "--with", "rotor_angle_ripple"],
    "fit lugre": ["fit", "lugre", "LOG", "--params", "PARAMS", "--json"],
    "fit frf": ["fit", "frf", "LOG", "--params", "PARAMS", "--json"],
    "estimate": ["estimate", "LOG", "--params", "PARAMS", "--json"],
    "compare": ["compare", "LOG", "--params", "PARAMS", "--json"],
    "diagnose": ["diagnose", "LOG", "--params", "PARAMS", "--json"],
}
#: commands that read a log without needing any particular signal or sample count
READERS = {"info", "info --json", "export"}


def _run(template: list[str], **files) -> tuple[int, list[str]]:
    argv = []
    for a in template:
        for key, value in files.items():
            a = a.replace(key, str(value))
        argv.append(a)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(argv)
    return code, err.getvalue().splitlines()


def _assert_clean_failure(code: int, lines: list[str], bad: Path, allow_success: bool = False) -> None:
    text = "\n".join(lines)
    assert "Traceback" not in text and "internal error" not in text, text
    assert code != 70, text
    read_as_far_as_it_goes = any(ln.startswith(f"epsrig: note: {bad}: truncated") for ln in lines)
    if code == 0 and (allow_success or read_as_far_as_it_goes):
        return
    assert code != 0, f"exit 0 on a bad {bad.name}:\n{text}"
    errors = [ln for ln in lines if ln.startswith("epsrig: error:")]
    assert len(errors) == 1, text
    assert str(bad) in errors[0], f"the error does not name {bad}: {errors[0]}"


# ---------------------------------------------------------------------------------------------------
# inputs
def _write_log(path: Path, sig: dict, names: list[str], events=()) -> Path:
    with LogWriter(path, metadata={"procedure": "preload-id", "seed": 0}, chunk_size=1 << 14) as w:
        w.add_signals("/signals", names)
        for e in events:
            w.write_event(e["t"], e["kind"], e.get("detail", ""), **(e.get("params") or {}))
        t = sig["t"]
        for i in range(0, max(len(t), 1), 400):
            if len(t):
                w.write_block("/signals", t[i: i + 400], np.column_stack([sig[k][i: i + 400] for k in names]))
    return path


@functools.cache
def _good_log() -> bytes:
    """A short, valid log (eq. 1d and eq. 3 hold) whose damaged copies are the bad inputs."""
    with tempfile.TemporaryDirectory() as d:
        return _write_log(Path(d) / "good.mcap", synth(T=3.0), SIGNALS).read_bytes()


def _bad_log(kind: str, data: st.DataObject, good: bytes, d: Path) -> tuple[Path, bool]:
    """A bad log of `kind` in folder d: (path, whether reading it as far as it goes may succeed)."""
    p = d / "bad.mcap"
    if kind == "empty":
        p.write_bytes(b"")
    elif kind == "random":
        p.write_bytes(data.draw(st.binary(min_size=1, max_size=4096), label="bytes"))
    elif kind == "mcap magic, random body":
        p.write_bytes(good[:8] + data.draw(st.binary(max_size=2048), label="body"))
    elif kind == "truncated":
        cut = data.draw(st.integers(1, len(good) - 1), label="cut at byte")
        p.write_bytes(good[:cut])
        return p, True
    elif kind == "missing signals":
        drop = data.draw(st.sets(st.sampled_from(SIGNALS[:4]), min_size=1), label="dropped")
        _write_log(p, synth(T=3.0), [s for s in SIGNALS if s not in drop])
        if drop == {"phi_rot"}:  # optional for the friction balance (diagnose, fit friction): they may
            return p, True       # succeed; what needs it (the estimator) must still fail cleanly
    elif kind == "too few samples":
        n = data.draw(st.integers(0, 3), label="samples")
        sig = {k: v[:n] for k, v in synth(T=1.0).items()}
        _write_log(p, sig, SIGNALS)
    elif kind == "not found":
        p = d / "no-such-log.mcap"
    return p, False


@functools.cache
def _preload_log() -> bytes:
    """A short preload-id-like log with enough constant-speed windows for eq. (3), so that a fit
    with an effect gets as far as calling the effect's functions."""
    sig, events = synth_preload_log(speeds=(5.0, 20.0), loads=(0.0, 1500.0, 3000.0), reps=1, t_meas=0.5)
    sig["phi_rot"] = np.cumsum(sig["omega_rot"]) * 1e-3
    with tempfile.TemporaryDirectory() as d:
        return _write_log(Path(d) / "preload.mcap", sig, [k for k in sig if k != "t"], events).read_bytes()


LOG_KINDS = ["empty", "random", "mcap magic, random body", "truncated", "missing signals", "too few samples",
             "not found"]


@settings(SETTINGS, max_examples=60)
@given(data=st.data(), command=st.sampled_from(sorted(ANALYSES)), kind=st.sampled_from(LOG_KINDS))
def test_bad_logs(data, command, kind):
    with tempfile.TemporaryDirectory() as d:
        log, may_read = _bad_log(kind, data, _good_log(), Path(d))
        code, lines = _run(ANALYSES[command], LOG=log, PARAMS=EPS, OUT=d)
        tolerant = may_read or (command in READERS and kind in ("missing signals", "too few samples")) or (
            command == "estimate" and kind == "too few samples")  # a causal filter runs on any length
        _assert_clean_failure(code, lines, log, allow_success=tolerant)


# params files
FLOAT_KEYS = [("mechanics", "i_APA"), ("mechanics", "J_1m"), ("friction", "k0_pos"), ("friction", "kr_neg"),
              ("lugre", "sigma0"), ("estimator", "fs")]
WRONG = st.one_of(st.text(alphabet="abcxyz ", min_size=1, max_size=8).map(lambda s: f'"{s}"'),
                  st.just("true"), st.just("[1, 2]"), st.just("{ a = 1 }"), st.just('"5 mm"'),
                  st.just("-1.0e300"))


def _bad_params(data: st.DataObject, d: Path) -> Path:
    p = d / "bad-params.toml"
    kind = data.draw(st.sampled_from(["not TOML", "wrong type", "unknown key", "not found"]), label="params")
    text = EPS.read_text()
    if kind == "not TOML":
        p.write_text(text + "\n" + data.draw(st.sampled_from(["[[[", "k0_pos = ", "= 3", "[friction]\nx = 1\n"
                                                                  "x = 2"]), label="junk"))
    elif kind == "wrong type":
        section, key = data.draw(st.sampled_from(FLOAT_KEYS), label="key")
        p.write_text(_replace_key(text, section, key, data.draw(WRONG, label="value")))
    elif kind == "unknown key":
        p.write_text(text.replace("[friction]", "[friction]\nk0_zero = 1.0", 1))
    else:
        p = d / "no-such-params.toml"
    return p


def _replace_key(text: str, section: str, key: str, value: str) -> str:
    """eps.toml with `section.key` set to `value` (appended to the section when the file lacks it)."""
    out, in_section, done = [], False, False
    for line in text.splitlines():
        stripped = line.strip()
        if stripped.startswith("["):
            if in_section and not done:
                out.append(f"{key} = {value}")
                done = True
            in_section = stripped == f"[{section}]"
        elif in_section and stripped.split("=")[0].strip() == key:
            line, done = f"{key} = {value}", True
        out.append(line)
    if not done:
        out += ([] if in_section else [f"[{section}]"]) + [f"{key} = {value}"]
    return "\n".join(out) + "\n"


PARAMS_COMMANDS = ["fit friction", "fit friction --with stribeck", "fit lugre", "fit frf", "estimate", "compare",
                   "diagnose"]


@settings(SETTINGS, max_examples=30)
@given(data=st.data(), command=st.sampled_from(PARAMS_COMMANDS))
def test_bad_params_files(data, command):
    with tempfile.TemporaryDirectory() as d:
        log = Path(d) / "good.mcap"
        log.write_bytes(_good_log())
        params = _bad_params(data, Path(d))
        code, lines = _run(ANALYSES[command], LOG=log, PARAMS=params, OUT=d)
        _assert_clean_failure(code, lines, params)


# effect files
HEADER = "import numpy as np\nfrom estimator.effects import Effect, Param\n"
RAISES = ["1 / 0", "undefined_name", "[][3]", "{}['x']", "np.zeros(3) + np.zeros(4)", "int('x')",
          "raise RuntimeError('mine')", "raise SystemExit(3)", "import no_such_module"]


def _effect_file(data: st.DataObject, d: Path) -> Path:
    f = d / "user_effect.py"
    bad = data.draw(st.sampled_from(RAISES), label="statement")
    where = data.draw(st.sampled_from(["on import", "in columns_fn", "syntax", "no EFFECT"]), label="where")
    if where == "on import":
        f.write_text(HEADER + bad + "\n")
    elif where == "syntax":
        f.write_text(HEADER + "def columns(sig, nl)\n    return {}\n")
    elif where == "no EFFECT":
        f.write_text(HEADER + "X = 1\n")
    else:
        f.write_text(HEADER + f'''

def columns(sig, nl):
    {bad}
    return {{"c": sig["abs_omega"]}}


EFFECT = Effect(name="user_effect", summary="raises", doc="-", equation="T_extra = c",
                params=[Param("c", "Nm", 0.0)], uses=("omega_rot",), columns_fn=columns)
''')
    return f


EFFECT_COMMANDS = {
    "effects": ["effects", "--effect-file", "EFFECT"],
    "fit friction --with": ["fit", "friction", "LOG", "--with", "user_effect", "--effect-file", "EFFECT"],
    "diagnose --effect-file": ["diagnose", "LOG", "--params", "PARAMS", "--effect-file", "EFFECT", "--json"],
}


@settings(SETTINGS, max_examples=25)
@given(data=st.data(), command=st.sampled_from(sorted(EFFECT_COMMANDS)))
def test_bad_effect_files(data, command):
    with tempfile.TemporaryDirectory() as d:
        log = Path(d) / "good.mcap"
        log.write_bytes(_preload_log())
        effect = _effect_file(data, Path(d))
        code, lines = _run(EFFECT_COMMANDS[command], LOG=log, PARAMS=EPS, EFFECT=effect, OUT=d)
        # `effects` only lists: an effect whose columns_fn raises is not called there
        _assert_clean_failure(code, lines, effect, allow_success=command == "effects")


# imports
def _bad_import(data: st.DataObject, d: Path) -> Path:
    suffix = data.draw(st.sampled_from([".csv", ".mf4", ".mat"]), label="suffix")
    f = d / f"lab{suffix}"
    kind = data.draw(st.sampled_from(["empty", "random", "csv text"]), label="content")
    if kind == "empty":
        f.write_bytes(b"")
    elif kind == "random":
        f.write_bytes(data.draw(st.binary(min_size=1, max_size=2048), label="bytes"))
    else:
        header = data.draw(st.lists(st.sampled_from(["t", "T_sen", "F_r", "x [mm]", "", "t;T_sen", "1,5"]),
                                    min_size=1, max_size=4), label="header")
        rows = data.draw(st.lists(st.lists(st.sampled_from(["0", "1.5", "", "nan", "x", "1,5", "1e400", "-"]),
                                           min_size=0, max_size=5), max_size=4), label="rows")
        f.write_text("\n".join([",".join(header)] + [",".join(r) for r in rows]))
    return f


@settings(SETTINGS, max_examples=40)
@given(data=st.data())
def test_bad_imports(data):
    with tempfile.TemporaryDirectory() as d:
        f = _bad_import(data, Path(d))
        code, lines = _run(["import", "FILE", "--out", "OUT/x.mcap"], FILE=f, OUT=d)
        # random rows may happen to form a valid CSV with a 't' column
        _assert_clean_failure(code, lines, f, allow_success=f.suffix == ".csv")


def test_a_rig_that_cannot_open_leaves_no_log(tmp_path):
    """`--rig lab` on a machine without its CAN interfaces: one error line, and no log or recording
    of a run that never started."""
    code, lines = _run(["run", "step", "--rig", "lab", "--out", "OUT", "--no-live"], OUT=tmp_path)
    assert code == 2 and len(lines) == 1 and "cannot open" in lines[0], lines
    assert list(tmp_path.iterdir()) == []
