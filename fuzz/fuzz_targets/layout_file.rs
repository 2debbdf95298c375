#![no_main]
// Refusals are expected; a panic, a hang or unbounded memory is the bug.
libfuzzer_sys::fuzz_target!(|bytes: &[u8]| {
    let _ = psvmark::untrusted::Loader::LayoutFile.load(bytes);
});
