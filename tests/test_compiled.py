"""The compiled controller file: exact round trip, clear rejection of bad files, CLI."""

import json

import numpy as np
import pytest

from spikeosc.cli import main
from spikeosc.nef.compile import compile_controller
from spikeosc.nef.compiled import READABLE_VERSIONS, CompiledController, CompiledFileError
from spikeosc.nef.neurons import LIF, NeurogridQIF
from spikeosc.nef.paper import table1


@pytest.fixture(scope="module")
def ctrl():
    return compile_controller(table1(), neurons=24, tuning="measured", n_mesh=5, n_test=40, seed=3)


@pytest.fixture
def saved(ctrl, tmp_path):
    return ctrl.save(tmp_path / "c.npz")


def test_round_trip_is_bit_identical(ctrl, saved):
    back = CompiledController.load(saved)
    assert (back.robot, back.inputs, back.outputs, back.seed, back.version) == (
        ctrl.robot, ctrl.inputs, ctrl.outputs, ctrl.seed, ctrl.version)
    assert back.settings == json.loads(json.dumps(ctrl.settings))
    for a, b in zip(ctrl.pools, back.pools):
        for name in ("lo", "hi", "function_ranges", "encoders", "decoders", "mesh", "rates",
                     "decode_error"):
            x, y = getattr(a, name), getattr(b, name)
            assert x.dtype == y.dtype and x.shape == y.shape
            assert x.tobytes() == y.tobytes(), name
        assert a.params.keys() == b.params.keys()
        for k in a.params:
            assert a.params[k].tobytes() == b.params[k].tobytes()
        assert (a.domain, a.outputs, a.functions, a.neuron) == (b.domain, b.outputs, b.functions, b.neuron)
    m = back.neuron_model(0)
    assert isinstance(m, NeurogridQIF) and m == ctrl.neuron_model(0)
    # the rebuilt model reproduces the stored closed-form behaviour of the stored neurons
    p = back.pools[0]
    U = m.drive(p.mesh @ p.encoders.T, p.dim)
    np.testing.assert_array_equal(m.rates(U, p.params), ctrl.neuron_model(0).rates(U, ctrl.pools[0].params))


def test_save_is_atomic_and_leaves_no_temp(ctrl, tmp_path):
    path = tmp_path / "sub" / "ctrl.npz"
    ctrl.save(path)
    ctrl.save(path)  # overwrite in place
    assert sorted(x.name for x in path.parent.iterdir()) == ["ctrl.npz"]


def test_truncated_file_is_rejected(saved):
    raw = saved.read_bytes()
    for cut in (len(raw) // 2, len(raw) - 100, 10):
        saved.write_bytes(raw[:cut])
        with pytest.raises(CompiledFileError, match="truncated or corrupt|not a spikeosc|missing"):
            CompiledController.load(saved)


def test_corrupt_bytes_are_rejected(saved):
    raw = bytearray(saved.read_bytes())
    # flip bytes in the middle of the data (inside some stored array): the zip CRC catches it
    for k in range(len(raw) // 3, len(raw) // 3 + 64):
        raw[k] ^= 0xFF
    saved.write_bytes(bytes(raw))
    with pytest.raises(CompiledFileError):
        CompiledController.load(saved)


def test_not_npz_and_missing_file(tmp_path):
    p = tmp_path / "x.npz"
    p.write_text("hello")
    with pytest.raises(CompiledFileError, match="truncated or corrupt"):
        CompiledController.load(p)
    with pytest.raises(CompiledFileError, match="does not exist"):
        CompiledController.load(tmp_path / "nope.npz")


def _rewrite(path, mutate):
    with np.load(path, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    mutate(data)
    with open(path, "wb") as fh:
        np.savez(fh, **data)


def test_incompatible_or_inconsistent_files_are_rejected(saved):
    def header(data):
        return json.loads(bytes(data["header"]).decode())

    def put(data, h):
        data["header"] = np.frombuffer(json.dumps(h).encode(), dtype=np.uint8)

    def version(data):
        h = header(data)
        h["format_version"] = max(READABLE_VERSIONS) + 1  # a version newer than any this reader knows
        put(data, h)

    _rewrite(saved, version)
    with pytest.raises(CompiledFileError, match="format version"):
        CompiledController.load(saved)


@pytest.mark.parametrize("mutation,match", [
    (lambda d: d.pop("pool1.decoders"), "pool1.decoders is missing"),
    (lambda d: d.__setitem__("pool0.encoders", d["pool0.encoders"][:-1]), "pool0.encoders has"),
    (lambda d: d.__setitem__("pool2.rates", d["pool2.rates"].astype(np.float32)), "pool2.rates has"),
    (lambda d: d.pop("pool0.params.x0"), "pool0.params.x0 is missing"),
    (lambda d: d.pop("header"), "no header"),
    (lambda d: d.__setitem__("header", np.frombuffer(b"{not json", dtype=np.uint8)), "not valid JSON"),
])
def test_inconsistent_arrays_are_rejected(ctrl, tmp_path, mutation, match):
    path = ctrl.save(tmp_path / "c.npz")
    _rewrite(path, mutation)
    with pytest.raises(CompiledFileError, match=match):
        CompiledController.load(path)


def test_pickles_are_not_loaded(tmp_path):
    path = tmp_path / "p.npz"
    with open(path, "wb") as fh:
        np.savez(fh, header=np.array([{"a": 1}], dtype=object))
    with pytest.raises(CompiledFileError):
        CompiledController.load(path)


def test_lif_controller_round_trip(tmp_path):
    c = compile_controller(table1(), neurons=8, neuron="lif", tuning="analytic", n_mesh=4, n_test=20)
    back = CompiledController.load(c.save(tmp_path / "lif.npz"))
    assert isinstance(back.neuron_model(2), LIF)
    assert back.pools[2].params["gain"].tobytes() == c.pools[2].params["gain"].tobytes()


def test_cli_build_inspect_and_bad_file(tmp_path, capsys):
    out = tmp_path / "c.npz"
    rc = main(["build", "--neurons", "16", "--n-mesh", "4", "--tuning", "analytic", "--seed", "2",
               "--out", str(out), "--quiet"])
    assert rc == 0 and out.is_file()
    c = CompiledController.load(out)
    assert c.seed == 2 and c.settings["neurons"] == 16 and len(c.pools) == 5
    capsys.readouterr()
    rc = main(["inspect", str(out), "--out", str(tmp_path / "figs")])
    text = capsys.readouterr().out
    assert rc == 0 and "silent" in text and "tau0 err %" in text
    pngs = list((tmp_path / "figs").glob("fig3_pool*.png"))
    assert len(pngs) == 1 and pngs[0].stat().st_size > 10000
    out.write_bytes(out.read_bytes()[:1000])
    rc = main(["inspect", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error: ") and err.count("\n") == 1
    rc = main(["build", "--neuron", "hh", "--out", str(out)])
    assert rc == 2 and "--neuron 'hh'" in capsys.readouterr().err
