#![no_main]
// The `part` target of rtx-fuzz: a returned error is a finding, reported as a crash.
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Err(e) = rtx_fuzz::part(data) {
        panic!("{e}");
    }
});
