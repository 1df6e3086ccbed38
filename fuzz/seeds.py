"""Hand-made seeds for the readers the CLI has no writer for (npz, FLAME model, kernel tensors,
transforms, PNG colour types, batch TOML). Writes under seeds/<target>/."""
import io, json, os, struct, sys, zlib, zipfile
import numpy as np

out = sys.argv[1]
def put(target, name, data):
    os.makedirs(f"{out}/{target}", exist_ok=True)
    open(f"{out}/{target}/{name}", "wb").write(data if isinstance(data, bytes) else data.encode())

def npz(arrays, compressed):
    b = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(b, **arrays)
    return b.getvalue()

r = np.random.default_rng(0)
seq = {"expr": r.standard_normal((2, 10)), "rotation": r.standard_normal((2, 3)), "neck_pose": np.zeros((2, 3)),
       "jaw_pose": r.standard_normal((2, 3)).astype("<f4"), "eyes_pose": np.zeros((2, 6)), "translation": np.ones((2, 3))}
put("npz", "flame_sequence_stored.npz", npz(seq, False))
put("npz", "flame_sequence_deflated.npz", npz(seq, True))
params = {"shape": r.standard_normal((1, 3)), "expr": r.standard_normal((1, 2)), "rotation": np.zeros((1, 3)),
          "neck_pose": np.zeros((1, 3)), "jaw_pose": np.zeros((1, 3)), "eyes_pose": np.zeros((1, 6)),
          "translation": np.zeros((1, 3)), "static_offset": np.zeros((1, 4, 3), "<f4"),
          "mask": np.array([1, 0, 1], "|u1"), "ids": np.array([[1, 2]], "<i8")}
put("npz", "flame_params.npz", npz(params, True))

def safetensors(tensors, metadata=None):
    header, payload = {}, b""
    if metadata:
        header["__metadata__"] = metadata
    for name, (dtype, a) in tensors.items():
        data = np.ascontiguousarray(a).tobytes()
        header[name] = {"dtype": dtype, "shape": list(a.shape), "data_offsets": [len(payload), len(payload) + len(data)]}
        payload += data
    h = json.dumps(header, separators=(",", ":")).encode()
    h += b" " * (-len(h) % 8)
    return struct.pack("<Q", len(h)) + h + payload, h, payload

nv = 4
flame = {"v_template": ("F64", r.standard_normal((nv, 3))), "shapedirs": ("F32", r.standard_normal((nv, 3, 5)).astype("<f4")),
         "posedirs": ("F64", np.zeros((36, nv * 3))), "J_regressor": ("F64", np.full((5, nv), 0.25)),
         "weights": ("F32", np.full((nv, 5), 0.2, "<f4")), "faces": ("I32", np.array([[0, 1, 2], [0, 2, 3]], "<i4")),
         "uvs": ("F32", np.array([[0, 0], [1, 0], [1, 1], [0, 1]], "<f4")), "face_uvs": ("I64", np.array([[0, 1, 2], [0, 2, 3]], "<i8"))}
file, h, p = safetensors(flame, {"n_shape": "3"})
put("flame_model", "tiny_flame.safetensors", file)
put("flame_model_parts", "tiny_flame.parts", h + b"\0" + p)

kt = {"input": ("F32", r.standard_normal((2, 3, 3)).astype("<f4")), "grid": ("F32", r.uniform(-1, 1, (4, 2)).astype("<f4")),
      "faces": ("I32", np.array([[0, 1, 2]], "<i4")), "w": ("F64", np.ones(3))}
file, h, p = safetensors(kt, {"beta1": "0.9", "steps": "3"})
put("kernel_tensors", "grid_sample.safetensors", file)

def png(w, h, color, depth, alpha_rows):
    chans = {0: 1, 2: 3, 4: 2, 6: 4}[color]
    bpp = chans * depth // 8
    raw = b"".join(b"\0" + bytes((x * 37 + y * 11 + k) % 256 for x in range(w) for k in range(bpp)) for y in range(h))
    chunk = lambda t, d: struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d))
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth, color, 0, 0, 0)) + \
        chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")
for color, depth in [(0, 8), (2, 16), (4, 8), (6, 8), (6, 16)]:
    put("png", f"c{color}_d{depth}_5x3.png", png(5, 3, color, depth, 0))

frame = {"timestep_index": 0, "camera_index": 1, "camera_id": "222200037", "transform_matrix": np.eye(4).tolist(),
         "file_path": "images/00000_01.png", "flame_param_path": "flame_param/00000.npz", "fg_mask_path": "m.png"}
put("transforms", "transforms_train.json", json.dumps({"fl_x": 100.0, "fl_y": 100.0, "cx": 16, "cy": 16, "w": 32, "h": 32,
    "frames": [frame, dict(frame, timestep_index=1, camera_id=None, w=64)]}, indent=1))
