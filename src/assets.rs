//! Where the bundled files (the default model, the default rig, the sample dataset) are found at run time,
//! so a binary copied or installed away from the source tree still finds them.

use std::path::{Path, PathBuf};

/// The environment variable naming a folder laid out like the repository's `assets/`.
pub const ASSETS_ENV: &str = "PSVMARK_ASSETS";

/// The bundled default model.
pub fn default_model_path() -> PathBuf {
    bundled("models/default.safetensors")
}

/// The bundled virtual camera rig (`synth --rig` without a path).
pub fn default_rig_path() -> PathBuf {
    bundled("rigs/default.rig.json")
}

/// The bundled sample dataset.
pub fn samples_dir() -> PathBuf {
    bundled("samples")
}

/// `relative` under the first assets folder that has it: `$PSVMARK_ASSETS`, `assets/`
/// beside the executable, `../share/psvmark/assets/` from it, then the source tree's
/// `assets/` (where `cargo run` and the tests find it). When none has it the source tree's
/// path is returned, so the error that follows names the usual place.
pub fn bundled(relative: &str) -> PathBuf {
    find_in(&asset_roots(), relative)
}

fn asset_roots() -> Vec<PathBuf> {
    let mut roots: Vec<PathBuf> = std::env::var_os(ASSETS_ENV).filter(|v| !v.is_empty()).map(PathBuf::from).into_iter().collect();
    if let Some(exe_dir) = std::env::current_exe().ok().as_deref().and_then(Path::parent) {
        roots.push(exe_dir.join("assets"));
        roots.push(exe_dir.join("../share/psvmark/assets"));
    }
    roots.push(source_assets());
    roots
}

fn source_assets() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets")
}

fn find_in(roots: &[PathBuf], relative: &str) -> PathBuf {
    roots
        .iter()
        .map(|root| root.join(relative))
        .find(|path| path.exists())
        .unwrap_or_else(|| source_assets().join(relative))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_root_that_has_the_file_wins_and_the_source_tree_is_the_fallback() {
        let dir = tempfile::tempdir().unwrap();
        let (empty, installed) = (dir.path().join("empty"), dir.path().join("share"));
        std::fs::create_dir_all(installed.join("models")).unwrap();
        std::fs::write(installed.join("models/default.safetensors"), b"x").unwrap();
        let roots = [empty.clone(), installed.clone(), source_assets()];
        assert_eq!(find_in(&roots, "models/default.safetensors"), installed.join("models/default.safetensors"));
        assert_eq!(find_in(&roots, "samples"), source_assets().join("samples"));
        assert_eq!(find_in(&[empty], "nowhere"), source_assets().join("nowhere"));
        assert!(default_model_path().is_file() && samples_dir().is_dir());
    }
}
