//! The Kubernetes manifests of `deploy/k8s`: they parse, the render Job is an Indexed Job of
//! as many completions as shards, both Jobs share the parts volume, and their containers'
//! commands, run here with the environment the Jobs give them (`JOB_COMPLETION_INDEX` as
//! Kubernetes sets it), write the parts `rtxc render --shard K/N` writes and the image one
//! render writes, byte for byte.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use yaml_rust2::{Yaml, YamlLoader};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

fn manifest(name: &str) -> Yaml {
    let path = repo().join("deploy/k8s").join(name);
    let text = std::fs::read_to_string(&path).unwrap();
    let mut docs =
        YamlLoader::load_from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(docs.len(), 1, "{name}: one document");
    docs.remove(0)
}

/// The pod's only container.
fn container(job: &Yaml) -> &Yaml {
    let c = job["spec"]["template"]["spec"]["containers"]
        .as_vec()
        .expect("containers");
    assert_eq!(c.len(), 1);
    &c[0]
}

fn env(c: &Yaml) -> BTreeMap<String, String> {
    c["env"]
        .as_vec()
        .expect("env")
        .iter()
        .map(|e| {
            (
                e["name"].as_str().unwrap().to_string(),
                e["value"]
                    .as_str()
                    .expect("env values are strings")
                    .to_string(),
            )
        })
        .collect()
}

/// The claim behind the volume mounted at `path`.
fn claim_at(job: &Yaml, path: &str) -> String {
    let c = container(job);
    let mount = c["volumeMounts"]
        .as_vec()
        .unwrap()
        .iter()
        .find(|m| m["mountPath"].as_str() == Some(path))
        .unwrap_or_else(|| panic!("nothing is mounted at {path}"));
    let name = mount["name"].as_str().unwrap();
    let vol = job["spec"]["template"]["spec"]["volumes"]
        .as_vec()
        .unwrap()
        .iter()
        .find(|v| v["name"].as_str() == Some(name))
        .unwrap();
    vol["persistentVolumeClaim"]["claimName"]
        .as_str()
        .unwrap()
        .to_string()
}

/// Runs the container's command here with its environment, `overrides` and `extra`.
fn run_container(c: &Yaml, overrides: &BTreeMap<&str, String>, extra: &[(&str, String)]) {
    let mut argv: Vec<String> = c["command"]
        .as_vec()
        .unwrap()
        .iter()
        .chain(c["args"].as_vec().unwrap())
        .map(|a| a.as_str().unwrap().to_string())
        .collect();
    assert_eq!(argv[0], "/bin/sh");
    let bin = Path::new(env!("CARGO_BIN_EXE_rtxc")).parent().unwrap();
    let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap());
    let mut cmd = Command::new("/bin/sh");
    cmd.args(argv.drain(1..))
        .envs(env(c))
        .envs(overrides.iter().map(|(k, v)| (*k, v)))
        .envs(extra.iter().map(|(k, v)| (*k, v)))
        .env("PATH", path)
        .current_dir(repo());
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{cmd:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn the_manifests_shard_and_merge_as_the_command_line_does() {
    let render = manifest("render-job.yaml");
    let merge = manifest("merge-job.yaml");
    let volume = manifest("parts-volume.yaml");
    for (job, name) in [(&render, "rtx-render"), (&merge, "rtx-merge")] {
        assert_eq!(job["apiVersion"].as_str(), Some("batch/v1"));
        assert_eq!(job["kind"].as_str(), Some("Job"));
        assert_eq!(job["metadata"]["name"].as_str(), Some(name));
        assert_eq!(
            job["spec"]["template"]["spec"]["restartPolicy"].as_str(),
            Some("Never")
        );
    }
    assert_eq!(render["spec"]["completionMode"].as_str(), Some("Indexed"));
    let shards: u32 = env(container(&render))["SHARDS"].parse().unwrap();
    assert_eq!(
        render["spec"]["completions"].as_i64(),
        Some(shards as i64),
        "completions must equal SHARDS: one pod per shard"
    );
    assert!(render["spec"]["parallelism"].as_i64().unwrap() <= shards as i64);
    assert_eq!(env(container(&merge))["SHARDS"], shards.to_string());
    let parts = env(container(&render))["PARTS"].clone();
    assert_eq!(env(container(&merge))["PARTS"], parts);
    let claim = claim_at(&render, &parts);
    assert_eq!(claim_at(&merge, &parts), claim);
    assert_eq!(volume["kind"].as_str(), Some("PersistentVolumeClaim"));
    assert_eq!(volume["metadata"]["name"].as_str(), Some(claim.as_str()));
    assert_eq!(
        volume["spec"]["accessModes"][0].as_str(),
        Some("ReadWriteMany")
    );

    // The pods' commands, run here: each index writes the part of its shard.
    let dir = std::env::temp_dir().join(format!("rtx-k8s-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let scene = repo().join("examples/cornell.toml");
    let flags = "--size 24x16 --spp 2";
    let overrides = BTreeMap::from([
        ("SCENE", scene.display().to_string()),
        ("PARTS", dir.display().to_string()),
        ("RTX_ARGS", flags.to_string()),
    ]);
    let rtxc = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_rtxc"))
            .args(args)
            .args(flags.split(' '))
            .current_dir(repo())
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    for k in 0..shards {
        run_container(
            container(&render),
            &overrides,
            &[("JOB_COMPLETION_INDEX", k.to_string())],
        );
        let direct = dir.join(format!("direct-{k}.exr"));
        let shard = format!("{k}/{shards}");
        let d = direct.to_str().unwrap();
        rtxc(&[
            "render",
            scene.to_str().unwrap(),
            "--shard",
            &shard,
            "-o",
            d,
        ]);
        let pod = std::fs::read(dir.join(format!("part-{k}.exr"))).unwrap();
        assert!(
            pod == std::fs::read(&direct).unwrap(),
            "index {k}: the pod's part is not shard {shard}'s"
        );
    }
    let output = env(container(&merge))["OUTPUT"].clone();
    run_container(container(&merge), &overrides, &[]);
    let single = dir.join("single.exr");
    rtxc(&[
        "render",
        scene.to_str().unwrap(),
        "-o",
        single.to_str().unwrap(),
    ]);
    assert!(
        std::fs::read(dir.join(&output)).unwrap() == std::fs::read(&single).unwrap(),
        "the merge Job's image differs from one render"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
