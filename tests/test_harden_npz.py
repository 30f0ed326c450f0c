"""Issue 29, the ``.npz`` reader: every hostile result file is one line, never a traceback,
a hang or a memory blow-up (``plot``, ``animate``, ``report`` and the API's ``load_any``).

A short single_joint run is saved once; each case mutates its members (missing keys, bad
JSON, truncation, NaN or empty time axes, mismatched lengths, wrong ranks, pickles, a header
claiming 1e13 elements, zip bombs, FIFOs and devices, names that would be mathtext).
"""

from __future__ import annotations

import io
import json
import os
import struct
import threading
import zipfile
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from zmpguard.cli.main import main
from zmpguard.runtime.errors import SimulationError


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    import yaml

    from zmpguard.runtime.bundled import bundled_text
    from zmpguard.runtime.library import load_build
    from zmpguard.runtime.scenario import load_scenario_for
    from zmpguard.runtime.simulate import simulate

    sj = load_build("single_joint")
    data = yaml.safe_load(bundled_text("zmpguard.runtime", "scenarios", "single_joint_push"))
    res = simulate(sj, load_scenario_for(sj, {**data, "duration": 0.6, "pushes": data["pushes"][:1]}))
    out = tmp_path_factory.mktemp("npz")
    path = res.save(out, "run")["npz"]
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    return path, arrays


def _write(tmp: Path, arrays: dict, name: str = "bad.npz") -> Path:
    p = tmp / name
    np.savez(p, **arrays)
    return p


def _header_npy(shape: tuple, dtype: str = "<f8") -> bytes:
    """A .npy member whose header claims ``shape`` with no data behind it."""
    header = repr({"descr": dtype, "fortran_order": False, "shape": shape}).encode() + b" "
    header += b" " * ((64 - (10 + len(header) + 1) % 64) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header


def _mutations(saved, tmp: Path) -> dict[str, tuple[Path, str]]:
    """case -> (file, a word the one line must hold)."""
    path, a = saved
    cases: dict[str, tuple[Path, str]] = {}

    def put(case, arrays, word):
        cases[case] = (_write(tmp, arrays, f"{case}.npz"), word)

    put("missing mode", {k: v for k, v in a.items() if k != "mode"}, "mode")
    put("bad scenario JSON", {**a, "scenario_json": np.array("{not json")}, "scenario_json")
    put("summary JSON a list", {**a, "summary_json": np.array("[1, 2]")}, "summary_json")
    put("NaN time", {**a, "t": np.full_like(a["t"], np.nan)}, "'t'")
    put("empty time", {**a, "t": np.zeros(0)}, "'t'")
    put("time 1e9 s", {**a, "t": a["t"] * 1e9 / a["t"][-1]}, "'t'")
    put("time backwards", {**a, "t": a["t"][::-1].copy()}, "'t'")
    put("short zmp", {**a, "zmp": a["zmp"][:-5]}, "zmp")
    put("q one-dimensional", {**a, "q": a["q"][:, 0]}, "'q'")
    put("points wrong rank", {**a, "points": a["points"][:, 0]}, "'points'")
    put("text where numbers", {**a, "zmp": a["zmp"].astype(str)}, "'zmp'")
    put("mode 7", {**a, "mode": np.full_like(a["mode"], 7)}, "mode")
    put("segments out of range", {**a, "segments": np.array([[0, 99]])}, "segments")
    put("mathtext joint", {**a, "joint_names": np.array(["a$\\frac{$b"])}, "joint_names")
    put("mathtext scenario name", {**a, "scenario_json": np.array(json.dumps(
        {**json.loads(str(a["scenario_json"])), "name": "a$\\frac{$b"}))}, "name")
    put("path robot name", {**a, "description_json": np.array(json.dumps(
        {**json.loads(str(a["description_json"])), "name": "../../x"}))}, "name")
    put("deep JSON", {**a, "summary_json": np.array("[" * 50 + "]" * 50)}, "summary_json")
    obj = {**a, "zmp": np.array([{"x": 1}], dtype=object)}
    p = tmp / "pickle.npz"
    np.savez(p, **obj, allow_pickle=True)
    cases["pickled member"] = (p, "pickled")
    data = path.read_bytes()
    (tmp / "truncated.npz").write_bytes(data[: len(data) // 2])
    cases["truncated"] = (tmp / "truncated.npz", "npz")
    (tmp / "empty.npz").write_bytes(b"")
    cases["empty"] = (tmp / "empty.npz", "npz")
    (tmp / "nul.npz").write_bytes(b"\x00" * 4096)
    cases["NUL bytes"] = (tmp / "nul.npz", "npz")
    (tmp / "text.npz").write_text("hello")
    cases["text file"] = (tmp / "text.npz", "npz")
    # a member whose header claims 1e13 float64 (80 TB): refused from the header
    with zipfile.ZipFile(tmp / "claims.npz", "w") as zf:
        for k, v in a.items():
            if k != "zmp":
                buf = io.BytesIO()
                np.save(buf, v)
                zf.writestr(f"{k}.npy", buf.getvalue())
        zf.writestr("zmp.npy", _header_npy((10_000_000_000_000,)))
    cases["header claims 1e13"] = (tmp / "claims.npz", "zmp")
    # a member truncated after a valid header
    with zipfile.ZipFile(tmp / "short_member.npz", "w") as zf:
        for k, v in a.items():
            buf = io.BytesIO()
            np.save(buf, v)
            zf.writestr(f"{k}.npy", buf.getvalue()[:-8] if k == "q" else buf.getvalue())
    cases["member truncated"] = (tmp / "short_member.npz", "truncated")
    fifo = tmp / "fifo.npz"
    os.mkfifo(fifo)
    cases["FIFO"] = (fifo, "regular file")
    cases["/dev/zero"] = (Path("/dev/zero"), "regular file")
    cases["folder"] = (tmp, "folder")
    return cases


@pytest.fixture(scope="module")
def mutations(saved, tmp_path_factory):
    return _mutations(saved, tmp_path_factory.mktemp("mut"))


CASES = ["missing mode", "bad scenario JSON", "summary JSON a list", "NaN time", "empty time", "time 1e9 s",
         "time backwards", "short zmp", "q one-dimensional", "points wrong rank", "text where numbers", "mode 7",
         "segments out of range", "mathtext joint", "mathtext scenario name", "path robot name", "deep JSON",
         "pickled member", "truncated", "empty", "NUL bytes", "text file", "header claims 1e13", "member truncated",
         "FIFO", "/dev/zero", "folder"]


def _in_time(fn, seconds: float = 20.0):
    """Run ``fn`` in a thread; fail (instead of hanging the suite) when it blocks."""
    box: dict = {}

    def run():
        try:
            box["value"] = fn()
        except BaseException as exc:  # noqa: BLE001 - handed to the test
            box["error"] = exc

    th = threading.Thread(target=run, daemon=True)
    th.start()
    th.join(seconds)
    assert not th.is_alive(), "blocked"
    if "error" in box:
        raise box["error"]
    return box.get("value")


@pytest.mark.parametrize("case", CASES)
def test_load_any_refuses_in_one_line(mutations, case):
    from zmpguard.runtime.runinfo import load_any

    path, word = mutations[case]
    with pytest.raises(SimulationError) as ei:
        _in_time(lambda: load_any(path))
    msg = str(ei.value)
    assert "\n" not in msg and word in msg and str(path) in msg, msg
    assert "allow_pickle" not in msg and "out of memory" not in msg


@pytest.mark.parametrize("cmd", ["plot", "animate", "report"])
@pytest.mark.parametrize("case", ["missing mode", "NaN time", "pickled member", "truncated", "FIFO",
                                  "header claims 1e13", "mathtext joint"])
def test_cli_readers_refuse(mutations, tmp_path, cmd, case):
    path, word = mutations[case]
    args = {"plot": ["plot", str(path), "--out", str(tmp_path)],
            "animate": ["animate", str(path), "-o", str(tmp_path / "a.gif")],
            "report": ["report", str(path), "-o", str(tmp_path / "r.html")]}[cmd]
    r = _in_time(lambda: CliRunner().invoke(main, args))
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error: "), r.stderr + r.stdout
    assert word in lines[0] and "Traceback" not in r.stderr and "allow_pickle" not in lines[0]
    assert list(tmp_path.iterdir()) == []


def test_unknown_members_are_never_read(saved, tmp_path):
    """A zip bomb in a member zmpguard does not use is left compressed; one it uses is
    bounded from its header before it inflates."""
    from zmpguard.runtime.inputs import NpzField, read_npz

    _, a = saved
    p = tmp_path / "bomb.npz"
    with zipfile.ZipFile(p, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        buf = io.BytesIO()
        np.save(buf, a["t"])
        zf.writestr("t.npy", buf.getvalue())
        zf.writestr("junk.npy", _header_npy((8 << 20,)) + bytes(64 << 20))  # 64 MiB of zeros
    assert p.stat().st_size < 1 << 20
    d = read_npz(p, {"t": NpzField("f", ("T",), True)}, SimulationError, max_inflated=1 << 20)
    assert set(d) == {"t"}
    with pytest.raises(SimulationError, match="inflate"):
        read_npz(p, {"t": NpzField("f", ("T",)), "junk": NpzField("f", (None,))}, SimulationError,
                 max_inflated=16 << 20)


def test_too_many_members(tmp_path):
    from zmpguard.runtime.inputs import MAX_NPZ_MEMBERS, NpzField, read_npz

    p = tmp_path / "many.npz"
    np.savez(p, **{f"k{i}": np.zeros(1) for i in range(MAX_NPZ_MEMBERS + 1)})
    with pytest.raises(SimulationError, match="members"):
        read_npz(p, {"k0": NpzField("f")}, SimulationError)


def test_a_good_file_round_trips(saved):
    from zmpguard.runtime.runinfo import load_any

    path, a = saved
    res = load_any(path)
    np.testing.assert_array_equal(res.t, a["t"])
    np.testing.assert_array_equal(res.zmp, a["zmp"])
    assert res.mode.dtype.kind == "i" and res.scenario.name == "single_joint_push"
