//! Sharded launches: `rtxc render --shard` and `rtxc trace --shard` parts merged by
//! `rtxc merge` give the bytes one unsharded run writes; a merge refuses incomplete,
//! duplicated or foreign parts, naming them; a shard killed part way leaves no part, and
//! its rerun repairs the merge. The oracle is the unsharded run's file, compared byte for
//! byte.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn rtxc(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_rtxc"))
        .args(args)
        .current_dir(repo())
        .output()
        .expect("spawn rtxc");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn ok(args: &[&str]) {
    let (success, err) = rtxc(args);
    assert!(success, "rtxc {}: {err}", args.join(" "));
}

fn fails(args: &[&str]) -> String {
    let (success, err) = rtxc(args);
    assert!(!success, "rtxc {} succeeded", args.join(" "));
    err
}

/// A fresh folder for one test's files.
fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rtx-shard-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Renders `scene` whole and in `n` shards of `split`, merges, and compares the bytes.
fn check_render(dir: &Path, scene: &str, flags: &[&str], split: &str, n: u32, ext: &str) {
    let whole = dir.join(format!("whole.{ext}"));
    let mut args = vec!["render", scene, "-o", s(&whole)];
    args.extend(flags);
    ok(&args);
    let mut parts = Vec::new();
    // Shards out of order, as array tasks finish.
    for k in (0..n).rev() {
        let part = dir.join(format!("part-{k}.exr"));
        let shard = format!("{k}/{n}");
        let mut args = vec![
            "render",
            scene,
            "--shard",
            &shard,
            "--split",
            split,
            "-o",
            s(&part),
        ];
        args.extend(flags);
        ok(&args);
        parts.push(part);
    }
    let merged = dir.join(format!("merged.{ext}"));
    let mut args = vec!["merge"];
    args.extend(parts.iter().map(|p| s(p)));
    args.extend(["-o", s(&merged)]);
    ok(&args);
    assert!(
        std::fs::read(&whole).unwrap() == std::fs::read(&merged).unwrap(),
        "{scene} {flags:?} in {n} shards by {split}: the merged {ext} differs from one render's"
    );
}

#[test]
fn tile_and_sample_shards_merge_to_the_bytes_of_one_render() {
    let dir = scratch("render");
    for scene in [
        "examples/figure4.toml",
        "examples/whitted.toml",
        "examples/julia.toml",
        "examples/lod.toml",
    ] {
        check_render(&dir, scene, &["--size", "40x30"], "tiles", 3, "exr");
    }
    // The path tracer: samples with their own random numbers, split both ways, on the JIT
    // and on the interpreter, to EXR and PNG.
    let cornell = ["--size", "24x24", "--spp", "7"];
    for (split, n) in [("tiles", 4), ("samples", 3), ("samples", 7), ("samples", 1)] {
        check_render(&dir, "examples/cornell.toml", &cornell, split, n, "exr");
    }
    let interp = ["--size", "16x16", "--spp", "5", "--backend", "interp"];
    check_render(&dir, "examples/cornell.toml", &interp, "samples", 2, "png");
    check_render(&dir, "examples/cornell.toml", &interp, "tiles", 3, "exr");
    // The JIT's state scheduler takes its tiles of lanes across the shard's tiles.
    let regroup = ["--size", "33x20", "--spp", "2", "--schedule", "regroup"];
    check_render(&dir, "examples/cornell.toml", &regroup, "tiles", 2, "exr");
    let groups = ["--size", "37x23", "--schedule", "groups"];
    check_render(&dir, "examples/whitted.toml", &groups, "tiles", 3, "exr");
    check_render(
        &dir,
        "examples/ao.toml",
        &["--size", "48x40"],
        "tiles",
        2,
        "png",
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_merge_names_missing_duplicated_and_foreign_parts() {
    let dir = scratch("refuse");
    let part = |name: &str, args: &[&str]| {
        let p = dir.join(name);
        let mut a = vec!["render", "examples/cornell.toml", "-o", s(&p)];
        if !args.contains(&"--size") {
            a.extend(["--size", "16x16"]);
        }
        a.extend(["--spp", "4"]);
        a.extend(args);
        ok(&a);
        p
    };
    let p0 = part("a0.exr", &["--shard", "0/3"]);
    let p1 = part("a1.exr", &["--shard", "1/3"]);
    let p2 = part("a2.exr", &["--shard", "2/3"]);
    let other_size = part("b2.exr", &["--shard", "2/3", "--size", "16x8"]);
    let samples = part("c2.exr", &["--shard", "2/3", "--split", "samples"]);
    let other_programs = part("d2.exr", &["--shard", "2/3", "--passes", "none"]);
    let out = dir.join("out.exr");
    let merge = |parts: &[&PathBuf]| {
        let mut a = vec!["merge"];
        a.extend(parts.iter().map(|p| s(p)));
        a.extend(["-o", s(&out)]);
        fails(&a)
    };
    let e = merge(&[&p0, &p2]);
    assert!(e.contains("shard 1/3 is missing"), "{e}");
    let e = merge(&[&p0, &p1, &p1, &p2]);
    assert!(
        e.contains("a1.exr and") && e.contains("both hold shard 1/3"),
        "{e}"
    );
    let e = merge(&[&p0, &p1, &other_size]);
    assert!(
        e.contains("b2.exr does not belong") && e.contains("`height`"),
        "{e}"
    );
    let e = merge(&[&p0, &p1, &samples]);
    assert!(
        e.contains("c2.exr does not belong") && e.contains("`split`"),
        "{e}"
    );
    let e = merge(&[&p0, &p1, &other_programs]);
    assert!(e.contains("d2.exr does not belong"), "{e}");
    assert!(!out.exists(), "a refused merge wrote {}", out.display());
    // Not a part at all, and a shard of an image that cannot split that way.
    ok(&[
        "render",
        "examples/cornell.toml",
        "--size",
        "8x8",
        "-o",
        s(&out),
    ]);
    let e = merge(&[&out]);
    assert!(e.contains("not a part file"), "{e}");
    let e = fails(&[
        "render",
        "examples/cornell.toml",
        "--spp",
        "2",
        "--split",
        "samples",
        "--shard",
        "2/3",
        "-o",
        s(&dir.join("x.exr")),
    ]);
    assert!(
        e.contains("2 samples per pixel cannot be split into 3"),
        "{e}"
    );
    let e = fails(&[
        "render",
        "examples/cornell.toml",
        "--shard",
        "3/3",
        "-o",
        "x.exr",
    ]);
    assert!(e.contains("shard index must be below"), "{e}");
    let e = fails(&[
        "render",
        "examples/cornell.toml",
        "--shard",
        "0/3",
        "-o",
        "x.png",
    ]);
    assert!(e.contains("EXR"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[cfg(unix)]
#[test]
fn a_killed_shard_leaves_no_part_and_its_rerun_repairs_the_merge() {
    let dir = scratch("kill");
    let flags = ["--size", "96x96", "--spp", "48", "--split", "samples"];
    let render = |shard: &str, out: &Path| {
        let mut a = vec![
            "render",
            "examples/cornell.toml",
            "--shard",
            shard,
            "-o",
            s(out),
        ];
        a.extend(flags);
        a.iter().map(|x| x.to_string()).collect::<Vec<_>>()
    };
    let part1 = dir.join("part-1.exr");
    let mut child = Command::new(env!("CARGO_BIN_EXE_rtxc"))
        .args(render("1/2", &part1))
        .current_dir(repo())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(700));
    assert!(
        child.try_wait().unwrap().is_none(),
        "the shard finished before it could be killed: make the render longer"
    );
    child.kill().unwrap();
    let status = child.wait().unwrap();
    use std::os::unix::process::ExitStatusExt;
    assert_eq!(status.signal(), Some(9));
    let left: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
    assert!(left.is_empty(), "the killed shard left {left:?}");
    // The job's other shard, then the rerun of the killed one.
    let part0 = dir.join("part-0.exr");
    let a = render("0/2", &part0);
    ok(&a.iter().map(|x| x.as_str()).collect::<Vec<_>>());
    let e = fails(&["merge", s(&part0), "-o", s(&dir.join("merged.exr"))]);
    assert!(e.contains("shard 1/2 is missing"), "{e}");
    let a = render("1/2", &part1);
    ok(&a.iter().map(|x| x.as_str()).collect::<Vec<_>>());
    let merged = dir.join("merged.exr");
    ok(&["merge", s(&part0), s(&part1), "-o", s(&merged)]);
    let whole = dir.join("whole.exr");
    let mut a = vec!["render", "examples/cornell.toml", "-o", s(&whole)];
    a.extend(["--size", "96x96", "--spp", "48"]);
    ok(&a);
    assert!(std::fs::read(&whole).unwrap() == std::fs::read(&merged).unwrap());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn trace_shards_merge_to_the_answers_of_one_run() {
    let mesh = repo().join("../shared/scenes/bunny/bunny.obj");
    let camera = repo().join("../shared/scenes/bunny/camera.json");
    if !mesh.exists() {
        panic!("{} is missing (the shared scenes)", mesh.display());
    }
    let dir = scratch("trace");
    let t0 = Instant::now();
    for (query, backend) in [("closest", "jit"), ("any", "host")] {
        let base = [
            "trace",
            s(&mesh),
            "--camera",
            s(&camera),
            "--size",
            "120x90",
            "--query",
            query,
            "--backend",
            backend,
        ];
        let whole = dir.join(format!("whole-{query}"));
        let mut a = base.to_vec();
        a.extend(["--out", s(&whole)]);
        ok(&a);
        let mut parts = Vec::new();
        for k in 0..3 {
            let p = dir.join(format!("{query}-{k}"));
            let shard = format!("{k}/3");
            let mut a = base.to_vec();
            a.extend(["--shard", &shard, "--out", s(&p)]);
            ok(&a);
            parts.push(p);
        }
        let merged = dir.join(format!("merged-{query}"));
        let mut a = vec!["merge"];
        a.extend(parts.iter().rev().map(|p| s(p)));
        a.extend(["-o", s(&merged)]);
        ok(&a);
        let mut names: Vec<_> = std::fs::read_dir(&whole)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        names.sort();
        assert!(!names.is_empty());
        for n in names {
            assert!(
                std::fs::read(whole.join(&n)).unwrap() == std::fs::read(merged.join(&n)).unwrap(),
                "{query}: {n:?} differs"
            );
        }
        let e = fails(&["merge", s(&parts[0]), s(&parts[2]), "-o", s(&merged)]);
        assert!(e.contains("shard 1/3 is missing"), "{e}");
    }
    // Parts of another query do not belong; nor does a folder that is no part.
    let (c0, a1, c2) = (
        dir.join("closest-0"),
        dir.join("any-1"),
        dir.join("closest-2"),
    );
    let out = dir.join("mixed");
    let e = fails(&["merge", s(&c0), s(&a1), s(&c2), "-o", s(&out)]);
    assert!(
        e.contains("any-1 does not belong") && e.contains("`backend`"),
        "{e}"
    );
    let e = fails(&["merge", s(&c0), s(&dir.join("whole-any")), "-o", s(&out)]);
    assert!(e.contains("part.json"), "{e}");
    assert!(!out.exists());
    // Descriptions that claim more rays than the parts hold are refused before anything
    // that large is allocated.
    let mut forged = Vec::new();
    for k in 0..3 {
        let from = dir.join(format!("closest-{k}"));
        let to = dir.join(format!("forged-{k}"));
        std::fs::create_dir_all(&to).unwrap();
        for f in ["primary_t.f32", "primary_prim.i32"] {
            std::fs::copy(from.join(f), to.join(f)).unwrap();
        }
        let json = std::fs::read_to_string(from.join("part.json")).unwrap();
        let json = json.replace("\"count\": 10800", "\"count\": 1000000000000000000");
        assert!(json.contains("1000000000000000000"), "{json}");
        std::fs::write(to.join("part.json"), json).unwrap();
        forged.push(to);
    }
    let mut a = vec!["merge"];
    a.extend(forged.iter().map(|p| s(p)));
    a.extend(["-o", s(&out)]);
    let e = fails(&a);
    assert!(e.contains("the parts hold 10800 answers"), "{e}");
    eprintln!("trace shards in {:.1} s", t0.elapsed().as_secs_f64());
    let _ = std::fs::remove_dir_all(&dir);
}
