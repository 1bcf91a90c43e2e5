"""Files written by numpy itself, an independent writer, through the CLI."""

import numpy as np

from conftest import run


def test_arrays_of_the_users_own_pass_through_the_cli(cli, wiping_file, tmp_path):
    # A user's file: our arrays plus their own (a string array, an int matrix), written
    # by numpy with deflate, which our writer never uses.
    with np.load(wiping_file) as raw:
        arrays = {name: raw[name] for name in ("x", "u", "group")}
    arrays["session"] = np.array(["left", "right"])
    arrays["trial_ids"] = np.arange(12, dtype=np.int32).reshape(3, 4)
    source = tmp_path / "mine.npz"
    np.savez_compressed(source, **arrays)

    out = tmp_path / "with_jacobian.npz"
    run(cli, "jacobians", "--robot", "iiwa7", "--data", source, "--out", out)
    with np.load(out) as kept:
        assert kept["session"].tolist() == ["left", "right"]
        assert np.array_equal(kept["trial_ids"], arrays["trial_ids"])
        assert kept["trial_ids"].dtype == np.int32
        assert kept["jacobian"].shape == (len(arrays["x"]), 9, 7)
        assert np.array_equal(kept["u"], arrays["u"])


def test_learn_constraint_streams_the_files_numpy_writes(cli, wiping_file, tmp_path):
    # learn-constraint reads .npz files in blocks: numpy's stored (savez) and deflated
    # (savez_compressed) members and a Fortran-ordered jacobian give the model of the
    # CLI's own file, byte for byte; float32 copies are other data, but still learn.
    with np.load(wiping_file) as raw:
        arrays = {name: raw[name] for name in raw.files}

    def learn(path):
        out = tmp_path / (path.stem + ".json")
        run(cli, "learn-constraint", "--data", path, "--rows", 3, "--out", out)
        return out.read_bytes()

    expected = learn(wiping_file)
    fortran = dict(arrays, jacobian=np.asfortranarray(arrays["jacobian"]))
    for name, save, data in [
        ("stored", np.savez, arrays),
        ("deflated", np.savez_compressed, arrays),
        ("fortran", np.savez, fortran),
    ]:
        path = tmp_path / f"{name}.npz"
        save(path, **data)
        assert learn(path) == expected, name
    single = {k: v.astype(np.float32) if v.dtype == np.float64 else v for k, v in arrays.items()}
    path = tmp_path / "float32.npz"
    np.savez_compressed(path, **single)
    model = learn(path)
    assert b'"nppe"' in model and model != expected
