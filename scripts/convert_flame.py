#!/usr/bin/env python3
"""Convert your own FLAME model pickle into the texavatars model file (.safetensors).

FLAME is licence-gated (https://flame.is.tue.mpg.de), so texavatars does not ship it; run
this once on your copy. Needs only Python 3 and numpy (no chumpy, scipy or torch):

    python3 scripts/convert_flame.py generic_model.pkl flame.safetensors \
        --uv-obj head_template_mesh.obj

Output arrays (float64 unless noted; see data/src/flame/model_file.rs and docs/flame.md):
    v_template [V,3], shapedirs [V,3,S+E], posedirs [36,V*3], J_regressor [5,V] (dense),
    weights [V,5], faces [F,3] int32, and with --uv-obj: uvs [T,2], face_uvs [F,3] int32.
Metadata: n_shape (S, 300 for FLAME 2020/2023), source file name.

The file is written by hand in the safetensors layout: an 8-byte little-endian header
length, a JSON header (dtype, shape, data_offsets per array; padded with spaces to 8
bytes), then the raw little-endian data.
"""

import argparse
import json
import os
import pickle
import sys

import numpy as np

FLAME_PARENTS = [0, 1, 1, 1]  # kintree_table[0][1:]; the root's parent is -1 / 2^32-1


class _Chumpy:
    """Stands in for chumpy objects: the pickled state holds the array as `x`."""

    def __init__(self, *args, **kwargs):
        if args:  # pickled as Ch(x) rather than through its state
            self.__dict__["x"] = args[0]

    def __setstate__(self, state):
        self.__dict__.update(state if isinstance(state, dict) else {"x": state})


class _Sparse:
    """Stands in for scipy.sparse csc/csr matrices: keeps data, indices, indptr, shape."""

    def __init__(self, *args, **kwargs):
        pass

    def __setstate__(self, state):
        self.__dict__.update(state)


class _Unpickler(pickle.Unpickler):
    def find_class(self, module, name):
        if module.split(".")[0] == "chumpy":
            return _Chumpy
        if module.startswith("scipy.sparse"):
            return type(name, (_Sparse,), {})
        return super().find_class(module, name)


def to_array(name, value):
    if isinstance(value, np.ndarray):
        return value
    if isinstance(value, _Chumpy):
        if "x" not in value.__dict__:
            sys.exit(f"{name}: chumpy object without an array (keys {sorted(value.__dict__)})")
        return to_array(name, value.__dict__["x"])  # x may itself be a wrapped Ch
    if isinstance(value, _Sparse):
        d = value.__dict__
        shape = tuple(d.get("_shape") or d.get("shape"))
        data, indices, indptr = (np.asarray(d[k]) for k in ("data", "indices", "indptr"))
        dense = np.zeros(shape, dtype=np.float64)
        kind = type(value).__name__
        for major in range(len(indptr) - 1):
            for p in range(indptr[major], indptr[major + 1]):
                if kind.startswith("csc"):
                    dense[indices[p], major] += data[p]
                elif kind.startswith("csr"):
                    dense[major, indices[p]] += data[p]
                else:
                    sys.exit(f"{name}: unsupported sparse matrix type {kind}")
        return dense
    return np.asarray(value)


def read_obj_uvs(path):
    """vt list and, per face, (vertex indices, uv indices), 0-based; triangles only."""
    uvs, faces, face_uvs = [], [], []
    with open(path) as f:
        for line in f:
            parts = line.split()
            if not parts:
                continue
            if parts[0] == "vt":
                uvs.append([float(parts[1]), float(parts[2])])
            elif parts[0] == "f":
                if len(parts) != 4:
                    sys.exit(f"{path}: only triangles are supported, found: {line.strip()}")
                corners = [c.split("/") for c in parts[1:]]
                if any(len(c) < 2 or not c[1] for c in corners):
                    sys.exit(f"{path}: face without texture coordinates: {line.strip()}")
                faces.append([int(c[0]) - 1 for c in corners])
                face_uvs.append([int(c[1]) - 1 for c in corners])
    return np.array(uvs, dtype=np.float32), np.array(faces), np.array(face_uvs, dtype=np.int32)


def write_safetensors(path, arrays, metadata):
    dtypes = {np.dtype("<f8"): "F64", np.dtype("<f4"): "F32", np.dtype("<i4"): "I32"}
    header, blobs, offset = {}, [], 0
    for name, a in arrays.items():
        a = np.ascontiguousarray(a)
        if a.dtype not in dtypes:
            sys.exit(f"internal: {name} has dtype {a.dtype}")
        blob = a.astype(a.dtype.newbyteorder("<")).tobytes()
        header[name] = {"dtype": dtypes[a.dtype], "shape": list(a.shape), "data_offsets": [offset, offset + len(blob)]}
        blobs.append(blob)
        offset += len(blob)
    header["__metadata__"] = metadata
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(len(text).to_bytes(8, "little"))
        f.write(text)
        for blob in blobs:
            f.write(blob)
    os.replace(tmp, path)  # a failed run leaves no half-written model file


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("pkl", help="generic_model.pkl or flame2023.pkl")
    ap.add_argument("out", help="output .safetensors")
    ap.add_argument("--uv-obj", help="head_template_mesh.obj (FLAME's UV layout; same faces)")
    ap.add_argument("--n-shape", type=int, default=300, help="shape components in shapedirs (rest: expression)")
    args = ap.parse_args()

    with open(args.pkl, "rb") as f:
        m = _Unpickler(f, encoding="latin1").load()
    need = ["v_template", "shapedirs", "posedirs", "J_regressor", "weights", "f", "kintree_table"]
    missing = [k for k in need if k not in m]
    if missing:
        sys.exit(f"{args.pkl}: missing {missing}; is this a FLAME model pickle?")
    a = {k: to_array(k, m[k]) for k in need}

    v = a["v_template"].astype("<f8")
    nv = v.shape[0]
    shapedirs = a["shapedirs"].astype("<f8")
    posedirs = a["posedirs"].astype("<f8")
    checks = [
        ("v_template", v.shape, (nv, 3)),
        ("shapedirs", shapedirs.shape[:2], (nv, 3)),
        ("posedirs", posedirs.shape, (nv, 3, 36)),
        ("J_regressor", a["J_regressor"].shape, (5, nv)),
        ("weights", a["weights"].shape, (nv, 5)),
        ("f", a["f"].shape[1:], (3,)),
    ]
    for name, got, want in checks:
        if tuple(got) != want:
            sys.exit(f"{args.pkl}: {name} has shape {got}, expected {want}")
    if list(a["kintree_table"][0][1:]) != FLAME_PARENTS:
        sys.exit(f"{args.pkl}: kintree_table {a['kintree_table'].tolist()} is not FLAME's joint tree")
    if shapedirs.shape[2] <= args.n_shape:
        sys.exit(f"{args.pkl}: shapedirs has {shapedirs.shape[2]} components, need more than --n-shape {args.n_shape}")

    faces = a["f"].astype("<i4")
    out = {
        "v_template": v,
        "shapedirs": shapedirs,
        # [V,3,36] -> [36, V*3], the layout LBS multiplies the pose feature with.
        "posedirs": posedirs.reshape(-1, 36).T,
        "J_regressor": a["J_regressor"].astype("<f8"),
        "weights": a["weights"].astype("<f8"),
        "faces": faces,
    }
    if args.uv_obj:
        uvs, obj_faces, face_uvs = read_obj_uvs(args.uv_obj)
        if obj_faces.shape != faces.shape or not (obj_faces == faces).all():
            sys.exit(f"{args.uv_obj}: its faces differ from the model's; use the OBJ that comes with this FLAME version")
        out["uvs"] = uvs
        out["face_uvs"] = face_uvs
    meta = {"n_shape": str(args.n_shape), "source": os.path.basename(args.pkl)}
    write_safetensors(args.out, out, meta)
    print(f"wrote {args.out}: {nv} vertices, {faces.shape[0]} faces, "
          f"{args.n_shape} shape + {shapedirs.shape[2] - args.n_shape} expression components"
          + (f", {out['uvs'].shape[0]} uvs" if args.uv_obj else ", no uvs (pass --uv-obj or use --template when importing)"))


if __name__ == "__main__":
    main()
