//! A real Slurm: `deploy/slurm/local-cluster.sh` starts munged, slurmctld and slurmd on
//! this machine; `deploy/slurm/submit.sh` submits a render as a job array with a merge job
//! that depends on it; the merged image must be the bytes of one render on this machine.
//! Both splits run: tiles (AO) and samples (the path tracer). The daemons are stopped by
//! their pid files whatever happens.
//!
//! Needs root and Debian's `slurm-wlm` and `munge`. Without them the test says why and
//! passes, unless `REQUIRE_SLURM=1` (as CI sets), where a skip is a failure.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

/// Why Slurm cannot run here, if it cannot.
fn unavailable() -> Option<String> {
    let root = Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| o.stdout.trim_ascii() == b"0");
    if !root {
        return Some("not root (the local cluster runs its daemons as SlurmUser=root)".into());
    }
    for tool in ["munged", "slurmctld", "slurmd", "sbatch", "squeue"] {
        let found = Command::new("sh")
            .args(["-c", &format!("command -v {tool}")])
            .output()
            .is_ok_and(|o| o.status.success());
        if !found {
            return Some(format!(
                "{tool} is not installed (apt-get install slurm-wlm munge)"
            ));
        }
    }
    None
}

/// Stops the cluster when dropped, so a failing assertion leaves no daemon behind.
struct Cluster {
    dir: PathBuf,
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = Command::new("bash")
            .arg(repo().join("deploy/slurm/local-cluster.sh"))
            .arg("stop")
            .arg(&self.dir)
            .status();
    }
}

fn run(cmd: &mut Command) -> String {
    let out = cmd.output().expect("spawn");
    assert!(
        out.status.success(),
        "{cmd:?} failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn a_job_array_renders_and_merges_to_the_bytes_of_one_render() {
    if let Some(why) = unavailable() {
        if std::env::var("REQUIRE_SLURM").is_ok_and(|v| v == "1") {
            panic!("REQUIRE_SLURM=1 but Slurm cannot run here: {why}");
        }
        eprintln!("skipped: {why}");
        return;
    }
    let dir = std::env::temp_dir().join(format!("rtx-slurm-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let cluster = Cluster {
        dir: dir.join("cluster"),
    };
    // Ports free now, so that a cluster left running by a killed earlier run is no clash.
    let ports: Vec<String> = {
        let held: Vec<std::net::TcpListener> = (0..2)
            .map(|_| std::net::TcpListener::bind("0.0.0.0:0").unwrap())
            .collect();
        held.iter()
            .map(|l| l.local_addr().unwrap().port().to_string())
            .collect()
    };
    run(Command::new("bash")
        .arg(repo().join("deploy/slurm/local-cluster.sh"))
        .arg("start")
        .arg(&cluster.dir)
        .env("SLURMCTLD_PORT", &ports[0])
        .env("SLURMD_PORT", &ports[1]));
    let conf = cluster.dir.join("slurm.conf");
    let rtxc = env!("CARGO_BIN_EXE_rtxc");
    let jobs = [
        ("ao", "examples/ao.toml", vec!["--size", "64x48"], 4),
        (
            "path",
            "examples/cornell.toml",
            vec!["--size", "32x32", "--spp", "8", "--split", "samples"],
            3,
        ),
    ];
    let mut ids = Vec::new();
    for (name, scene, flags, n) in &jobs {
        let out = dir.join(format!("{name}.exr"));
        let submitted = run(Command::new("bash")
            .arg(repo().join("deploy/slurm/submit.sh"))
            .arg(scene)
            .arg(&out)
            .arg(n.to_string())
            .args(flags)
            .env("SLURM_CONF", &conf)
            .env("RTXC", rtxc)
            // Each task one CPU, so `--threads 1` from the task's allocation: two tasks run
            // at a time on this node, and the bytes must not depend on it.
            .env("SBATCH_ARGS", "--cpus-per-task=1")
            .current_dir(repo()));
        // "render array 12, merge 13"
        let merge_id = submitted.trim().rsplit(' ').next().unwrap().to_string();
        ids.push(merge_id);
    }
    // Bounded polling: every merge job gone from the queue.
    let start = Instant::now();
    loop {
        let queue = run(Command::new("squeue")
            .args(["-h", "-o", "%i %T"])
            .env("SLURM_CONF", &conf));
        if queue.trim().is_empty() {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(240),
            "the jobs did not finish in 240 s; still queued:\n{queue}\nlogs in {}",
            cluster.dir.join("log").display()
        );
        std::thread::sleep(Duration::from_millis(500));
    }
    for ((name, scene, flags, n), merge_id) in jobs.iter().zip(&ids) {
        let out = dir.join(format!("{name}.exr"));
        let parts = dir.join(format!("{name}.exr.parts"));
        let log = parts.join(format!("merge-{merge_id}.out"));
        assert!(
            out.exists(),
            "{name}: the merge job wrote no image; its log:\n{}",
            std::fs::read_to_string(&log).unwrap_or_else(|e| format!("{}: {e}", log.display()))
        );
        let single = dir.join(format!("{name}-single.exr"));
        run(Command::new(rtxc)
            .args(["render", scene, "-o"])
            .arg(&single)
            .args(flags.iter().filter(|f| !["--split", "samples"].contains(f)))
            .current_dir(repo()));
        assert!(
            std::fs::read(&out).unwrap() == std::fs::read(&single).unwrap(),
            "{name}: {n} Slurm shards merged differ from one render"
        );
        let tasks = std::fs::read_dir(&parts)
            .unwrap()
            .filter(|e| {
                let n = e.as_ref().unwrap().file_name();
                n.to_string_lossy().starts_with("part-")
            })
            .count();
        assert_eq!(tasks, *n, "{name}: parts written");
    }
    drop(cluster);
    let _ = std::fs::remove_dir_all(&dir);
}
