//! `rtxc bench --accuracy`: the table, the CSV and the plot for a scene as given and moved
//! far away, with the default mode's edge rays neither leaking nor hitting twice.

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[test]
fn the_accuracy_bench_writes_its_table_csv_and_plot() {
    let scene = root().join("../shared/scenes/cornell_box");
    if !scene.exists() {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must have {}",
            scene.display()
        );
        eprintln!("skipped: {} is not here", scene.display());
        return;
    }
    let dir = std::env::temp_dir().join(format!("rtx-accuracy-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (csv, svg, dump) = (dir.join("a.csv"), dir.join("a.svg"), dir.join("edges"));
    let out = Command::new(env!("CARGO_BIN_EXE_rtxc"))
        .args([
            "bench",
            "--accuracy",
            "--repeats",
            "1",
            "--width",
            "32",
            "--height",
            "24",
        ])
        .args(["--edge-rays", "500", "--far", "1e5", "--csv"])
        .arg(&csv)
        .arg("--plot")
        .arg(&svg)
        .arg("--dump-edge-rays")
        .arg(&dump)
        .arg(&scene)
        .output()
        .expect("run rtxc");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table: Vec<&str> = stdout
        .lines()
        .filter(|l| l.starts_with("| cornell_box"))
        .collect();
    assert_eq!(table.len(), 6, "{stdout}");
    let text = std::fs::read_to_string(&csv).unwrap();
    let rows: Vec<Vec<&str>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len(), 6, "{text}");
    for r in &rows {
        // scene, placement, mode, ..., edge_rays (13), occluded (14), leaks (15), doubles (16).
        let edge: usize = r[13].parse().unwrap();
        assert!(edge >= 250, "{text}");
        if r[2] != "f32/fast" {
            assert_eq!((r[15], r[16]), ("0", "0"), "{}: {text}", r[2]);
        }
        if r[2] == "f64/watertight" {
            assert_eq!(
                (r[8], r[10]),
                ("0", "0"),
                "the reference disagrees with itself: {text}"
            );
        }
    }
    assert!(rows.iter().any(|r| r[1] == "moved by 1e5"), "{text}");
    let plot = std::fs::read_to_string(&svg).unwrap();
    assert!(
        plot.starts_with("<svg") && plot.contains("f32/watertight"),
        "{plot}"
    );
    for f in ["vertices.f32", "indices.u32", "edge_rays.f32", "owners.u32"] {
        assert!(dump.join("cornell_box-as-given").join(f).is_file(), "{f}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
