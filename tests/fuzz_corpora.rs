//! Replays the fuzz targets' inputs on stable Rust (`fuzz/`; the fuzzing itself needs
//! nightly and cargo-fuzz, see docs/robustness.md): every loader of a user file gets
//! - its seeds (`fuzz/seeds/<target>/`: real files of that kind), which must load;
//! - what the fuzzer found, minimised (`fuzz/replay/<target>/`, by `fuzz/minimise.sh`), the
//!   inputs that once broke a loader (`fuzz/regressions/<target>/`) and, where a fuzzing run
//!   left one, its whole corpus (`fuzz/corpus/<target>/`, not committed): these may be
//!   refused but must never panic.

use psvmark::untrusted::Loader;
use std::path::{Path, PathBuf};

fn files(folder: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(folder) else { return Vec::new() };
    let mut files: Vec<PathBuf> = entries.flatten().map(|entry| entry.path()).filter(|path| path.is_file()).collect();
    files.sort();
    files
}

fn fuzz_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz")
}

#[test]
fn every_seed_loads() {
    for loader in Loader::ALL {
        let seeds = files(&fuzz_dir().join("seeds").join(loader.name()));
        assert!(!seeds.is_empty(), "{}: no seeds", loader.name());
        for seed in seeds {
            let bytes = std::fs::read(&seed).unwrap();
            if let Err(error) = loader.load(&bytes) {
                panic!("{}: seed {} is refused: {error}", loader.name(), seed.display());
            }
        }
    }
}

#[test]
fn no_corpus_or_regression_input_panics() {
    let mut panics = Vec::new();
    let mut replayed = 0;
    for loader in Loader::ALL {
        // The checkpoint target's inputs are whole checkpoints, too big to keep: its seeds are replayed.
        let replay = files(&fuzz_dir().join("replay").join(loader.name()));
        assert!(!replay.is_empty() || loader == Loader::Checkpoint, "{}: no minimised corpus in fuzz/replay", loader.name());
        for kind in ["replay", "regressions", "corpus"] {
            for input in files(&fuzz_dir().join(kind).join(loader.name())) {
                let bytes = std::fs::read(&input).unwrap();
                replayed += 1;
                if std::panic::catch_unwind(|| loader.load(&bytes)).is_err() {
                    panics.push(input.display().to_string());
                }
            }
        }
    }
    assert!(panics.is_empty(), "{} of {replayed} inputs panic: {panics:#?}", panics.len());
}
