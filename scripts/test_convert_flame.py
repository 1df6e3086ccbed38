#!/usr/bin/env python3
"""Check scripts/convert_flame.py on a fake FLAME pickle (needs numpy, like the script).

The pickle is built the way FLAME's is: `shapedirs` and `weights` as chumpy `Ch` objects,
`J_regressor` as a scipy.sparse `csc_matrix`, everything else numpy, with stand-in classes
registered under the chumpy/scipy module names so neither package is needed. Values follow
closed formulas (see `value`) that trainer/tests/flame_model_file.rs recomputes, so the
fixture this writes can be checked from Rust:

    python3 scripts/test_convert_flame.py                 # check only
    python3 scripts/test_convert_flame.py --fixture trainer/tests/reference/convert_flame_fixture.safetensors

Exits non-zero on any mismatch.
"""

import json
import math
import os
import pickle
import struct
import subprocess
import sys
import tempfile
import types

import numpy as np

ROWS, COLS = 3, 4
NV = ROWS * COLS


def value(seed, shape):
    """sin(seed + 0.37 * flat index) * 0.01, C order: the formula the Rust test uses."""
    n = int(np.prod(shape))
    return np.array([math.sin(seed + 0.37 * i) * 0.01 for i in range(n)]).reshape(shape)


def fake_class(module, name):
    mod = sys.modules.setdefault(module, types.ModuleType(module))
    cls = type(name, (), {"__module__": module})
    cls.__qualname__ = name
    setattr(mod, name, cls)
    return cls


def grid_faces():
    faces = []
    for r in range(ROWS - 1):
        for c in range(COLS - 1):
            i = r * COLS + c
            faces += [[i, i + COLS, i + 1], [i + 1, i + COLS, i + COLS + 1]]
    return np.array(faces, dtype=np.uint32)


def read_safetensors(path):
    with open(path, "rb") as f:
        n = struct.unpack("<Q", f.read(8))[0]
        header = json.loads(f.read(n))
        data = f.read()
    meta = header.pop("__metadata__", {})
    kinds = {"F64": "<f8", "F32": "<f4", "I32": "<i4"}
    out = {}
    for k, v in header.items():
        a, b = v["data_offsets"]
        out[k] = np.frombuffer(data[a:b], dtype=kinds[v["dtype"]]).reshape(v["shape"])
    return out, meta


def main():
    fixture = sys.argv[sys.argv.index("--fixture") + 1] if "--fixture" in sys.argv else None
    Ch = fake_class("chumpy.ch", "Ch")
    Csc = fake_class("scipy.sparse._csc", "csc_matrix")
    sys.modules.setdefault("chumpy", types.ModuleType("chumpy"))
    sys.modules.setdefault("scipy", types.ModuleType("scipy"))
    sys.modules.setdefault("scipy.sparse", types.ModuleType("scipy.sparse"))

    def ch(a):
        o = Ch()
        o.__dict__.update({"x": a, "_dirty_vars": set()})
        return o

    jreg = np.abs(value(3.0, (5, NV)))
    jreg[jreg < 0.004] = 0.0  # make it genuinely sparse
    indptr, indices, data = [0], [], []
    for col in range(NV):
        rows = np.nonzero(jreg[:, col])[0]
        indices += list(rows)
        data += list(jreg[rows, col])
        indptr.append(len(indices))
    sparse = Csc()
    sparse.__dict__.update({"data": np.array(data), "indices": np.array(indices, dtype=np.int32),
                            "indptr": np.array(indptr, dtype=np.int32), "_shape": (5, NV), "maxprint": 50})
    faces = grid_faces()
    model = {
        "v_template": value(1.0, (NV, 3)),
        "shapedirs": ch(value(2.0, (NV, 3, 400))),
        "posedirs": value(4.0, (NV, 3, 36)),
        "J_regressor": sparse,
        "weights": ch(np.abs(value(5.0, (NV, 5)))),
        "f": faces,
        "kintree_table": np.array([[2**32 - 1, 0, 1, 1, 1], [0, 1, 2, 3, 4]], dtype=np.uint32),
        "bs_style": "lbs",
    }
    with tempfile.TemporaryDirectory() as tmp:
        pkl = os.path.join(tmp, "generic_model.pkl")
        with open(pkl, "wb") as f:
            pickle.dump(model, f, protocol=2)
        obj = os.path.join(tmp, "head_template_mesh.obj")
        with open(obj, "w") as f:
            for i in range(NV):
                f.write(f"v 0 0 0\nvt {i / NV} {1 - i / NV}\n")
            for tri in faces:
                f.write("f " + " ".join(f"{v + 1}/{v + 1}" for v in tri) + "\n")
        out = fixture or os.path.join(tmp, "flame.safetensors")
        script = os.path.join(os.path.dirname(os.path.abspath(__file__)), "convert_flame.py")
        subprocess.run([sys.executable, script, pkl, out, "--uv-obj", obj], check=True)
        got, meta = read_safetensors(out)

    checks = {
        "v_template": model["v_template"],
        "shapedirs": value(2.0, (NV, 3, 400)),
        "posedirs": value(4.0, (NV, 3, 36)).reshape(-1, 36).T,
        "J_regressor": jreg,
        "weights": np.abs(value(5.0, (NV, 5))),
        "faces": faces.astype(np.int32),
        "face_uvs": faces.astype(np.int32),
        "uvs": np.array([[i / NV, 1 - i / NV] for i in range(NV)], dtype=np.float32),
    }
    bad = [k for k, want in checks.items() if k not in got or got[k].shape != want.shape or not np.array_equal(got[k], want)]
    if meta.get("n_shape") != "300":
        bad.append(f"metadata {meta}")
    if bad:
        sys.exit(f"FAIL: {bad}")
    print(f"ok: {sorted(got)} match; metadata {meta}")


if __name__ == "__main__":
    main()
