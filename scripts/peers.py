#!/usr/bin/env python3
"""Ours and the peers side by side, in one run, on the same rays.

For each scene folder (mesh + camera.json), round after round (interleaved, so that a
machine that slows down slows every engine alike):

- Embree 4 single rays and Mitsuba 3 (the peer kit's `embree_bench.py`, `mitsuba_bench.py`),
- Embree 3's native C API: single rays, 8- and 16-wide packets, streams (`embree_c.sh`,
  which needs Debian's libembree-dev),
- rtx on the rays Embree dumped (`rtxc trace --rays`): the host's fixed-function queries
  with every traversal kernel this CPU has, in packets of eight and one ray at a time, and
  the ray-program path on the JIT,

then prints the markdown table of BENCHMARKS.md: medians over the rounds, Mrays/s primary
/ AO, and the ratios against the best single-ray peer and Embree's packets. Bytes per
triangle and build time come from `rtxc trace` and `embree_c.sh` (`bvh_mb`).

    cargo build --release -p rtxc
    python3 scripts/peers.py ../shared/scenes/* [--rounds 3] [--no-mitsuba] [--no-embree3]

The peer kit is for runs by hand (`bash ../shared/peers/setup.sh` once); never CI.
"""

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def run(cmd, env=None):
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if r.returncode != 0:
        sys.exit(f"failed ({r.returncode}): {' '.join(map(str, cmd))}\n{r.stderr[-2000:]}")
    return r.stdout + r.stderr


def mesh_of(scene):
    for p in sorted(scene.iterdir()):
        if p.suffix in (".obj", ".ply"):
            return p
    sys.exit(f"{scene}: no .obj or .ply")


TRIS = re.compile(r": ([0-9]+) triangles, loaded")
TRACE = re.compile(r"in [0-9.]+ s, ([0-9.]+) Mrays/s")
BUILD = re.compile(r"build ([0-9.]+) ms \(([0-9.]+) bytes/triangle\)")
DISAGREE = re.compile(r"against .*: (.*disagreements)")


def rtx_trace(rtxc, mesh, rays, any_hit, expect, backend, kernel, repeats, packets=True):
    cmd = [rtxc, "trace", mesh, "--rays", rays, "--expect", expect, "--backend", backend,
           "--repeats", str(repeats), "--stride", "7" if any_hit else "6",
           "--packets", "on" if packets else "off"]
    if any_hit:
        cmd += ["--query", "any"]
    env = dict(os.environ, RTX_KERNEL=kernel)
    out = run(cmd, env)
    m, b, d, t = TRACE.search(out), BUILD.search(out), DISAGREE.search(out), TRIS.search(out)
    if not (m and b and d and t):
        sys.exit(f"unexpected output of {' '.join(map(str, cmd))}:\n{out}")
    return float(m.group(1)), float(b.group(1)), float(b.group(2)), d.group(1), int(t.group(1))


def kernels(rtxc):
    out = subprocess.run([rtxc, "bench", "--kernels", "avx9", "--no-programs", "."],
                         capture_output=True, text=True).stderr
    m = re.search(r"this CPU has ([a-z0-9, ]+)\)", out)
    if not m:
        sys.exit(f"cannot list the kernels: {out}")
    return [k.strip() for k in m.group(1).split(",")]


def default_kernel(rtxc, scene):
    """The kernel traversal uses by default (`Kernel::selected`), from a tiny `rtxc bench`."""
    out = run([rtxc, "bench", scene, "--no-programs", "--width", "8", "--height", "8",
               "--repeats", "1"])
    m = re.search(r"^\| (?!scene )[^|]+ \| ([a-z0-9]+) \|", out, re.M)
    if not m:
        sys.exit(f"cannot find the default kernel in:\n{out}")
    return m.group(1)


def median(xs):
    return statistics.median(xs) if xs else float("nan")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenes", nargs="+", type=Path)
    ap.add_argument("--width", type=int, default=1024)
    ap.add_argument("--height", type=int, default=768)
    ap.add_argument("--ao", type=int, default=4)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=3, help="timed repeats per engine per round (fastest counts)")
    ap.add_argument("--peers", type=Path, default=ROOT.parent / "shared" / "peers")
    ap.add_argument("--rtxc", type=Path, default=ROOT / "target" / "release" / "rtxc")
    ap.add_argument("--no-mitsuba", action="store_true")
    ap.add_argument("--no-embree3", action="store_true")
    ap.add_argument("--json", type=Path, help="write every figure here")
    a = ap.parse_args()

    venv = Path(os.environ.get("PEERS_VENV", Path.home() / ".cache" / "peers-venv"))
    py = venv / "bin" / "python"
    if not py.exists():
        sys.exit(f"no peer virtualenv at {venv}: bash {a.peers}/setup.sh first")
    if not a.rtxc.exists():
        sys.exit(f"{a.rtxc}: cargo build --release -p rtxc first")
    ks = kernels(a.rtxc)
    best = default_kernel(a.rtxc, a.scenes[0])
    # Each kernel in packets (the default) and one ray at a time.
    runs = [(k, p) for k in ks for p in (True, False)]
    label = lambda k, p: k if p else f"{k} single"
    labels = [label(k, p) for k, p in runs]
    size = ["--width", str(a.width), "--height", str(a.height), "--ao", str(a.ao)]
    results = {}
    with tempfile.TemporaryDirectory(prefix="rtx-peers-") as tmp:
        tmp = Path(tmp)
        for scene in a.scenes:
            name, mesh = scene.name, mesh_of(scene)
            cam = scene / "camera.json"
            dump = tmp / name
            print(f"[{name}] dumping Embree's rays and answers", file=sys.stderr)
            run([py, a.peers / "embree_bench.py", mesh, "--camera", cam, *size, "--repeats", "1",
                 "--dump", dump])
            r = results[name] = {"kernels": labels, "rtx_host": {k: ([], []) for k in labels},
                                 "rtx_jit": ([], []), "embree4": ([], []), "mitsuba3": ([], []),
                                 "embree3": {}, "notes": []}
            for rnd in range(a.rounds):
                print(f"[{name}] round {rnd + 1} of {a.rounds}", file=sys.stderr)
                j = tmp / f"{name}-e4.json"
                run([py, a.peers / "embree_bench.py", mesh, "--camera", cam, *size,
                     "--repeats", str(a.repeats), "--json", j])
                e = json.loads(j.read_text())
                r["embree4"][0].append(e["primary_mrays_s"])
                r["embree4"][1].append(e["ao_mrays_s"])
                r["embree4_build_ms"] = e["build_s"] * 1e3
                if not a.no_mitsuba:
                    j = tmp / f"{name}-mi.json"
                    run([py, a.peers / "mitsuba_bench.py", mesh, "--camera", cam, *size,
                         "--repeats", str(a.repeats), "--json", j])
                    m = json.loads(j.read_text())
                    r["mitsuba3"][0].append(m["primary_mrays_s"])
                    r["mitsuba3"][1].append(m["ao_mrays_s"])
                if not a.no_embree3:
                    j = tmp / f"{name}-e3.json"
                    run(["bash", a.peers / "embree_c.sh", mesh, "--dump", dump, "--json", j,
                         "--quality", "high", "--repeats", str(a.repeats),
                         "--modes", "single,packet8,packet16,stream"])
                    c = json.loads(j.read_text())["configs"][0]
                    r["embree3_bvh_mb"] = c["bvh_mb"]
                    for mode, v in c["modes"].items():
                        p, ao = r["embree3"].setdefault(mode, ([], []))
                        p.append(v["primary_mrays_s"])
                        ao.append(v["ao_mrays_s"])
                for k, pk in runs:
                    p, bms, bpt, d1, r["triangles"] = rtx_trace(a.rtxc, mesh, dump / "primary_rays.f32", False, dump,
                                                "host", k, a.repeats, pk)
                    ao, _, _, d2, _ = rtx_trace(a.rtxc, mesh, dump / "ao_rays.f32", True, dump, "host",
                                             k, a.repeats, pk)
                    r["rtx_host"][label(k, pk)][0].append(p)
                    r["rtx_host"][label(k, pk)][1].append(ao)
                    r["rtx_build_ms"], r["rtx_bytes_per_triangle"] = bms, bpt
                    r["notes"].append(f"{label(k, pk)}: primary {d1}; AO {d2}")
                p, _, _, d1, _ = rtx_trace(a.rtxc, mesh, dump / "primary_rays.f32", False, dump, "jit",
                                        best, a.repeats)
                ao, _, _, d2, _ = rtx_trace(a.rtxc, mesh, dump / "ao_rays.f32", True, dump, "jit",
                                         best, a.repeats)
                r["rtx_jit"][0].append(p)
                r["rtx_jit"][1].append(ao)
                r["notes"].append(f"jit: primary {d1}; AO {d2}")
    if a.json:
        a.json.write_text(json.dumps(results, indent=1))

    def pair(v):
        return f"{median(v[0]):.2f} / {median(v[1]):.2f}"

    def ratio(x, y):
        return f"{median(x[0]) / median(y[0]):.2f} / {median(x[1]) / median(y[1]):.2f}"

    print(f"Mrays/s primary / AO, {a.width}x{a.height}, {a.ao} AO rays per hit, median of {a.rounds} "
          f"interleaved rounds (each engine's fastest of {a.repeats} repeats per round); rtx on "
          f"Embree's dumped rays.\n")
    print(f"| scene | rtx host ({best}) | rtx ray program (JIT) | Embree 4 single | Mitsuba 3 | "
          "Embree 3 best packet/stream | rtx / best single-ray peer | rtx / Embree packets | "
          "bytes/triangle rtx / Embree 3 | build ms rtx / Embree 4 |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, r in results.items():
        ours = r["rtx_host"][best]
        singles = [v for v in (r["embree4"], r["mitsuba3"]) if v[0]]
        peer = ([max(median(v[0]) for v in singles)], [max(median(v[1]) for v in singles)])
        packets = [v for m, v in r["embree3"].items() if m != "single"]
        pk = ([max(median(v[0]) for v in packets)], [max(median(v[1]) for v in packets)]) if packets else None
        tri = r.get("triangles") or 0
        e3b = r.get("embree3_bvh_mb")
        e3bpt = f"{e3b * 1e6 / tri:.0f}" if e3b and tri else "-"
        print(f"| {name} | {pair(ours)} | {pair(r['rtx_jit'])} | {pair(r['embree4'])} | "
              f"{pair(r['mitsuba3']) if r['mitsuba3'][0] else '-'} | {pair(pk) if pk else '-'} | "
              f"{ratio(ours, peer)} | {ratio(ours, pk) if pk else '-'} | "
              f"{r['rtx_bytes_per_triangle']:.0f} / {e3bpt} | {r['rtx_build_ms']:.0f} / {r['embree4_build_ms']:.0f} |")
    print("\nrtx host by kernel, in packets and single rays (Mrays/s primary / AO):\n")
    print("| scene | " + " | ".join(labels) + " |")
    print("|---|" + "---|" * len(labels))
    for name, r in results.items():
        print(f"| {name} | " + " | ".join(pair(r["rtx_host"][k]) for k in labels) + " |")
    print("\nAgreement with Embree (last round):")
    for name, r in results.items():
        for n in r["notes"][-len(labels) - 1:]:
            print(f"- {name} {n}")


if __name__ == "__main__":
    main()
