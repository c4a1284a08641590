//! Every fuzz target on its kept corpus (`fuzz/corpus/TARGET`): the seeds, and the inputs
//! of past findings once fixed, run in every `cargo test` as regression tests.

#[test]
fn every_target_handles_its_corpus() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz/corpus");
    let mut failures = Vec::new();
    for (name, target) in rtx_fuzz::TARGETS {
        let dir = root.join(name);
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .collect();
        files.sort();
        assert!(!files.is_empty(), "{name}: no corpus");
        for f in files {
            let data = std::fs::read(&f).unwrap();
            if let Err(e) = target(&data) {
                failures.push(format!("{}: {e}", f.display()));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}

/// The generator writes modules that verify, for inputs of every length.
#[test]
fn generated_modules_verify() {
    let mut state = 0x1234_5678_9abc_def1u64;
    let mut ok = 0;
    let mut seen = [0usize; 4];
    for len in 0..300 {
        let data: Vec<u8> = (0..len * 7)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                state as u8
            })
            .collect();
        if let Ok(g) = rtx_fuzz::gen::generate(&data) {
            rtx_reader::parse_and_verify(&g.text).unwrap_or_else(|e| panic!("{e:?}\n{}", g.text));
            ok += 1;
            for (k, what) in ["trace.f32", "call.u32 @cu", "call.f32 @cf", "call.indirect"]
                .iter()
                .enumerate()
            {
                seen[k] += g.text.contains(what) as usize;
            }
        }
    }
    assert!(ok > 250, "only {ok} of 300 inputs generated a module");
    // Each construct the generator knows shows up in a fair share of the programs.
    assert!(
        seen.iter().all(|&n| n > 20),
        "programs with trace, call, call of f32, indirect call: {seen:?}"
    );
}
