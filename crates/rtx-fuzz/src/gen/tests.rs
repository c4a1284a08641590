/// The generator reaches the 64-bit types: over a fixed set of inputs, every 64-bit
/// operation family and an f64 trace appear in some generated program, and each
/// program verifies.
#[test]
fn generated_programs_verify_and_use_64_bit_types() {
    let mut seen = std::collections::BTreeSet::new();
    let mut state = 0x1234_5678_9abc_def0u64;
    for _ in 0..200 {
        let data: Vec<u8> = (0..4000)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                state as u8
            })
            .collect();
        let Some(r) = super::generate_verified(&data) else {
            continue;
        };
        let (g, _) = r.unwrap_or_else(|e| panic!("{e}"));
        for needle in [
            "div.i64",
            "mul.u64",
            "shr.u64",
            "add.f64",
            "sqrt.f64",
            "sin.f64",
            "cvt.f32.f64",
            "cvt.f64.u64",
            "lt.f64",
            "lt.i64",
            "cross.f64x3",
            "trace.f64",
            "call.f64",
        ] {
            if g.text.contains(needle) {
                seen.insert(needle);
            }
        }
    }
    assert_eq!(seen.len(), 13, "only {seen:?}");
}
