"""Hostile avatar files made from a good one: metadata edits (the CRC covers the tensors only) and
header lies. Writes <out>/<name>.safetensors."""
import json, os, struct, sys, zlib
src, out = sys.argv[1], sys.argv[2]
os.makedirs(out, exist_ok=True)
a = open(src, "rb").read()
n = struct.unpack("<Q", a[:8])[0]
header, payload = json.loads(a[8:8 + n]), a[8 + n:]
meta = header["__metadata__"]

def write(name, h=None, p=None, raw=None):
    if raw is None:
        hb = json.dumps(h, separators=(",", ":")).encode()
        hb += b" " * (-len(hb) % 8)
        raw = struct.pack("<Q", len(hb)) + hb + (payload if p is None else p)
    open(f"{out}/{name}.safetensors", "wb").write(raw)

def with_meta(name, **edits):
    h = json.loads(json.dumps(header))
    for k, v in edits.items():
        h["__metadata__"][k] = v
    write(name, h)

def fc(name, **edits):
    c = json.loads(meta["forward_config"])
    for k, v in edits.items():
        if k.startswith("model."):
            c["model"][k[6:]] = v
        else:
            c[k] = v
    with_meta(name, forward_config=json.dumps(c))

def cams(name, **edits):
    c = json.loads(meta["cameras"])
    c[0].update(edits)
    with_meta(name, cameras=json.dumps(c))

fc("meta_g_huge", g=1 << 20)
fc("meta_g_usize_max", g=2**64 - 1)
fc("meta_r_huge", **{"model.r": 1 << 22})
fc("meta_width_huge", **{"model.geometry_widths": [1 << 40]})
fc("meta_feature_channels_huge", **{"model.feature_channels": 1 << 30})
fc("meta_many_layers", **{"model.appearance_convs": [2] * 1000})
fc("meta_intersections_huge", intersections_per_gaussian=3.0e38)
fc("meta_min_coverage_negative", min_coverage=-1.0)
fc("meta_g_zero", g=0)
cams("meta_camera_width_zero", width=0)
cams("meta_camera_width_max", width=2**32 - 1, height=2**32 - 1)
cams("meta_camera_fx_negative", fx=-84.0)
cams("meta_camera_fx_zero", fx=0.0)
cams("meta_camera_matrix_huge", world_to_camera=[[3e38] * 4] * 4)
with_meta("meta_cameras_empty", cameras="[]")
with_meta("meta_cameras_many", cameras=json.dumps(json.loads(meta["cameras"]) * 100))
with_meta("meta_downscale_huge", downscale="4294967295")
with_meta("meta_downscale_over_u32", downscale="18446744073709551615")
with_meta("meta_downscale_negative", downscale="-1")
with_meta("meta_iteration_nan", iteration="NaN")
with_meta("meta_forward_config_deep", forward_config="[" * 5000)
with_meta("meta_training_config_deep", training_config="[" * 5000 + "]" * 5000)
with_meta("meta_crc_missing", data_crc32="")
with_meta("meta_version_2", version="2")
# Header lies.
h = json.loads(json.dumps(header)); h["template.vertices"]["shape"] = [1000000000, 3]; write("lie_shape_billion_vertices", h)
h = json.loads(json.dumps(header)); h["template.faces"]["data_offsets"] = [0, 2**63]; write("lie_offsets_past_end", h)
write("lie_header_length_huge", raw=struct.pack("<Q", 2**63) + a[8:])
write("lie_header_length_past_end", raw=struct.pack("<Q", n + 1000) + a[8:8 + n])
write("lie_16_bytes_billion_vertices", raw=struct.pack("<Q", 8) + b'{"a":1} ')
tiny = {"template.vertices": {"dtype": "F32", "shape": [10**9, 3], "data_offsets": [0, 8]}}
hb = json.dumps(tiny).encode(); write("lie_billion_vertices_in_8_bytes", raw=struct.pack("<Q", len(hb)) + hb + b"\0" * 8)
write("truncated_payload", raw=a[: 8 + n + 100])

# Tensor edits with the CRC made to match (what a careful forger does).
def tensors():
    t = {}
    for k, v in header.items():
        if k != "__metadata__":
            b, e = v["data_offsets"]
            t[k] = (v["dtype"], list(v["shape"]), payload[b:e])
    return t

def write_tensors(name, t, meta_edits=None):
    h = {"__metadata__": dict(meta, **(meta_edits or {}))}
    p = b""
    crc = 0
    for k in sorted(t):
        dtype, shape, data = t[k]
        h[k] = {"dtype": dtype, "shape": shape, "data_offsets": [len(p), len(p) + len(data)]}
        p += data
        crc = zlib.crc32(data, zlib.crc32(k.encode(), crc))
    h["__metadata__"]["data_crc32"] = f"{crc:08x}"
    write(name, h, p)

t = tensors(); d, s, b = t["template.faces"]; t["template.faces"] = (d, s, struct.pack("<i", 10**9) + b[4:])
write_tensors("tensor_face_index_out_of_range", t)
t = tensors(); d, s, b = t["template.vertices"]; t["template.vertices"] = (d, s, struct.pack("<f", float("nan")) + b[4:])
write_tensors("tensor_vertex_nan", t)
t = tensors()
for k in ["template.vertices", "template.faces", "template.uvs", "template.face_uvs", "uv.sample_points"]:
    t[k] = (t[k][0], [0, t[k][1][1]], b"")
write_tensors("tensor_empty_template", t)
t = tensors(); d, s, b = t["template.face_uvs"]; t["template.face_uvs"] = (d, [s[0] - 1, 3], b[:-12])
write_tensors("tensor_face_uvs_fewer_than_faces", t)
t = tensors(); t["flame.shape"] = ("F64", [3], struct.pack("<3d", 1, 2, 3)); t["flame.static_offset"] = ("F64", [1, 3], b"\0" * 24)
write_tensors("tensor_static_offset_wrong_rows", t)
t = tensors(); t["extra.tensor"] = ("F32", [1], b"\0" * 4)
write_tensors("tensor_unexpected_name", t)
t = tensors(); d, s, b = t["background"]; t["background"] = ("F64", [3], b"\0" * 24)
write_tensors("tensor_background_dtype", t)
# A degenerate template (all vertices and UVs at one point): tables of nothing, tables of zero area.
t = tensors()
t["template.uvs"] = (t["template.uvs"][0], t["template.uvs"][1], b"\0" * len(t["template.uvs"][2]))
t["uv.sample_points"] = ("F32", [0, 2], b"")
write_tensors("tensor_uvs_all_zero", t)
