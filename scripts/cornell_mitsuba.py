#!/usr/bin/env python3
"""The Cornell box of `examples/cornell.toml` rendered by Mitsuba 3 (the peer kit's), for
comparison with `rtxc render examples/cornell.toml`: the same OBJ, split by its .mtl
materials (diffuse Kd; the `light` material an area emitter of radiance 20, its Ka), the
same camera, a path tracer of at most 16 bounces with a box pixel filter.

    bash ../shared/peers/setup.sh          # once
    rtxc render examples/cornell.toml --size 128x128 --spp 256 -o /tmp/rtx.exr
    ~/.cache/peers-venv/bin/python scripts/cornell_mitsuba.py /tmp/rtx.exr --spp 1024

Prints each channel's image mean for both and their difference in standard errors (each
image's from its pixels' noise, estimated against their 3x3 neighbourhoods), and the mean
absolute pixel difference. For hand runs only: the peer kit stays out of CI.
"""
import argparse
import json
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
SCENE = os.path.join(HERE, "..", "..", "shared", "scenes", "cornell_box")


def read_obj(path):
    """(vertices, {material: [triangles]}) from v, usemtl and f lines."""
    verts, groups, mat = [], {}, None
    for line in open(path):
        w = line.split()
        if not w:
            continue
        if w[0] == "v":
            verts.append([float(x) for x in w[1:4]])
        elif w[0] == "usemtl":
            mat = w[1]
        elif w[0] == "f":
            idx = []
            for s in w[1:]:
                i = int(s.split("/")[0])
                idx.append(i - 1 if i > 0 else len(verts) + i)
            for k in range(1, len(idx) - 1):
                groups.setdefault(mat, []).append([idx[0], idx[k], idx[k + 1]])
    return np.array(verts, np.float32), groups


def read_mtl(path):
    mats, cur = {}, None
    for line in open(path):
        w = line.split()
        if not w:
            continue
        if w[0] == "newmtl":
            cur = mats.setdefault(w[1], {})
        elif cur is not None and w[0] in ("Kd", "Ka", "Ke"):
            cur[w[0]] = [float(x) for x in w[1:4]]
    return mats


def noise_se(img):
    """Standard error of each channel's image mean, from each pixel's difference from the
    mean of its 8 neighbours (the variance of that difference is 9/8 of the pixel's)."""
    pad = np.pad(img, ((1, 1), (1, 1), (0, 0)), mode="edge")
    h, w = img.shape[:2]
    nb = sum(pad[1 + dy:1 + dy + h, 1 + dx:1 + dx + w] for dy in (-1, 0, 1) for dx in (-1, 0, 1)
             if (dy, dx) != (0, 0)) / 8.0
    var = ((img - nb) ** 2).mean(axis=(0, 1)) * 8.0 / 9.0
    return np.sqrt(var / (h * w))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("ours", help="rtxc's render of examples/cornell.toml (EXR)")
    ap.add_argument("--spp", type=int, default=1024)
    ap.add_argument("--out", help="write Mitsuba's image here (EXR)")
    a = ap.parse_args()
    import mitsuba as mi
    mi.set_variant("llvm_ad_rgb")
    ours = np.array(mi.Bitmap(a.ours), dtype=np.float64)[..., :3]
    h, w = ours.shape[:2]
    verts, groups = read_obj(os.path.join(SCENE, "cornell_box.obj"))
    mats = read_mtl(os.path.join(SCENE, "cornell_box.mtl"))
    cam = json.load(open(os.path.join(SCENE, "camera.json")))
    scene = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": int(os.environ.get("MI_DEPTH", "16")), "rr_depth": 4},
        "sensor": {
            "type": "perspective", "fov": cam["fov_y_deg"], "fov_axis": "y",
            "to_world": mi.ScalarTransform4f().look_at(origin=cam["eye"], target=cam["look_at"], up=cam["up"]),
            "sampler": {"type": "independent", "sample_count": a.spp},
            "film": {"type": "hdrfilm", "width": w, "height": h, "rfilter": {"type": "box"}},
        },
    }
    import tempfile
    tmp = tempfile.mkdtemp()
    scene = {k: v for k, v in scene.items() if not k.endswith("_emitter") and k not in groups}
    for name, tris in groups.items():
        tris = np.array(tris, np.uint32)
        used = np.unique(tris)
        remap = {int(v): i for i, v in enumerate(used)}
        faces = np.vectorize(remap.get)(tris).astype(np.uint32)
        p = verts[used]
        if name == "light":
            n = np.cross(p[faces[0][1]] - p[faces[0][0]], p[faces[0][2]] - p[faces[0][0]])
            if n[1] > 0:
                faces = faces[:, ::-1].copy()
        path = os.path.join(tmp, name + ".ply")
        with open(path, "w") as f:
            f.write("ply\nformat ascii 1.0\nelement vertex %d\nproperty float x\nproperty float y\n"
                    "property float z\nelement face %d\nproperty list uchar int vertex_indices\nend_header\n"
                    % (len(p), len(faces)))
            for v in p:
                f.write("%r %r %r\n" % tuple(float(x) for x in v))
            for t in faces:
                f.write("3 %d %d %d\n" % tuple(int(x) for x in t))
        m = mats.get(name, {"Kd": [0.7] * 3})
        s = {"type": "ply", "filename": path,
             # Two-sided, as the engine's surfaces are (Mitsuba's diffuse alone is black
             # from behind, and some of the box's faces are wound inward).
             "bsdf": {"type": "twosided", "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": m["Kd"]}}}}
        if name == "light":
            ka = m.get("Ke") or m.get("Ka")
            s["emitter"] = {"type": "area", "radiance": {"type": "rgb", "value": ka}}
        scene[name] = s
    img = mi.render(mi.load_dict(scene), spp=a.spp, seed=1)
    theirs = np.array(img, dtype=np.float64)[..., :3]
    if a.out:
        mi.Bitmap(np.array(img, dtype=np.float32)).write(a.out)
    mo, mt = ours.mean(axis=(0, 1)), theirs.mean(axis=(0, 1))
    se = np.sqrt(noise_se(ours) ** 2 + noise_se(theirs) ** 2)
    for c, name in enumerate("rgb"):
        print("%s: rtx %.5f, Mitsuba %.5f, difference %+.2f %% (%.2f standard errors)"
              % (name, mo[c], mt[c], 100 * (mo[c] - mt[c]) / mt[c], (mo[c] - mt[c]) / se[c]))
    mae = np.abs(ours - theirs).mean()
    flip = np.abs(ours[:, ::-1] - theirs).mean()
    print("mean absolute pixel difference %.5f (mirrored: %.5f), image mean %.5f" % (mae, flip, mt.mean()))


if __name__ == "__main__":
    sys.exit(main())
