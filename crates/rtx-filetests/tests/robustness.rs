//! No input makes the reader, the verifier, the passes or the interpreter panic or hang:
//! mutated versions of every example and filetest (bytes deleted, duplicated, replaced,
//! lines shuffled) are parsed and verified; what verifies goes through the default pass
//! pipeline, which must produce verified IR that computes the same launch output. A fixed seed keeps CI deterministic; RTXC_FUZZ_ITERS raises the count locally.

use std::path::Path;

struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        self.0 >> 33
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() as usize) % n.max(1)
    }
}

fn sources() -> Vec<String> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut out = Vec::new();
    let mut stack = vec![root.join("examples"), root.join("tests/filetests")];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rtx") {
                out.push(std::fs::read_to_string(p).unwrap());
            }
        }
    }
    assert!(out.len() > 10);
    out
}

const JUNK: &[&str] = &[
    "%",
    "@",
    "<",
    ">",
    "{",
    "}",
    ",",
    ":",
    "=",
    "\n",
    "\"",
    "-",
    "0x",
    "1e999",
    "f32x9",
    "node",
    "trace.f64",
    "payload",
    "reg %z: u32\n",
    "ret\n",
    "\u{ff}",
    "9999999999999999999999",
];

fn mutate(src: &str, rng: &mut Lcg) -> String {
    let mut b: Vec<u8> = src.as_bytes().to_vec();
    for _ in 0..1 + rng.below(4) {
        if b.is_empty() {
            break;
        }
        let i = rng.below(b.len());
        match rng.below(4) {
            0 => {
                let n = rng.below(40).min(b.len() - i);
                b.drain(i..i + n);
            }
            1 => {
                let n = rng.below(80).min(b.len() - i);
                let piece = b[i..i + n].to_vec();
                let j = rng.below(b.len());
                b.splice(j..j, piece);
            }
            2 => {
                let junk = JUNK[rng.below(JUNK.len())].as_bytes();
                b.splice(i..i, junk.iter().copied());
            }
            _ => b[i] = rng.next() as u8,
        }
    }
    String::from_utf8_lossy(&b).into_owned()
}

#[test]
fn mutated_inputs_never_panic() {
    let iters: usize = std::env::var("RTXC_FUZZ_ITERS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3000);
    let srcs = sources();
    let mut rng = Lcg(0x5eed);
    let mut rejected = 0;
    for _ in 0..iters {
        let src = mutate(&srcs[rng.below(srcs.len())], &mut rng);
        match rtx_reader::parse_and_verify(&src) {
            Ok(v) => {
                // Whatever verifies must print and parse back to the same module.
                let printed = rtx_ir::print_module(v.module());
                let back = rtx_reader::parse(&printed).expect("printed form parses");
                assert_eq!(&back, v.module());
                // The passes accept whatever verifies and produce verified IR.
                let opts = rtx_passes::Options {
                    verify_each: true,
                    scene: Some(rtx_passes::SceneFacts {
                        has_transforms: src.contains("; transform:"),
                        ..Default::default()
                    }),
                    ..Default::default()
                };
                let opt = rtx_passes::run(&v, rtx_passes::DEFAULT_PIPELINE, &opts, |_, _| {})
                    .unwrap_or_else(|e| panic!("{e}\ninput:\n{src}"));
                // And whatever verifies runs without panicking (errors are fine), with the
                // same output before and after the passes when both runs complete.
                if src.contains("; launch:") {
                    let launch = src
                        .replace("; config:", "; ignored:")
                        .replace("; launch:", "; config: fuel=20000\n; launch:");
                    let before = rtx_filetests::interpret::run(&v, &launch);
                    let after = rtx_filetests::interpret::run(&opt.module, &launch);
                    if let (Ok(b), Ok(a)) = (&before, &after) {
                        assert_eq!(b, a, "the passes changed the output of\n{src}");
                    }
                }
            }
            Err(d) => {
                rejected += 1;
                let text = rtx_reader::render("fuzz.rtx", &src, &d);
                assert!(text.contains("error"));
            }
        }
    }
    assert!(
        rejected > iters / 10,
        "the mutator should break most inputs"
    );
}
