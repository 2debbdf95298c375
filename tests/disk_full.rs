//! A full disk: saving labels, reports, predictions and checkpoints fails with an error
//! naming the file, and the file written before stays whole. Runs on a small tmpfs; skips
//! (saying so) where mounting one is not permitted (not root, or a container without
//! CAP_SYS_ADMIN).

use assert_cmd::Command;
use psvmark::ClassTable;
use psvmark::formats::label_file::LabelFile;
use psvmark::model::backend::Backend;
use psvmark::model::config::{Architecture, ModelConfig};
use psvmark::model::network::SegmentationNet;
use psvmark::model::weights::{CheckpointInfo, save_checkpoint};
use std::io::Write;
use std::path::{Path, PathBuf};

/// A tmpfs of a few hundred KB, unmounted when dropped.
struct SmallDisk {
    _dir: tempfile::TempDir,
    root: PathBuf,
}

impl SmallDisk {
    fn mount(kilobytes: u32) -> Option<Self> {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("disk");
        std::fs::create_dir(&root).unwrap();
        let mounted = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={kilobytes}k"), "tmpfs"])
            .arg(&root)
            .stderr(std::process::Stdio::null())
            .status()
            .is_ok_and(|status| status.success());
        mounted.then_some(Self { _dir: dir, root })
    }

    /// Writes a filler file until the disk refuses another byte.
    fn fill(&self) {
        let mut filler = std::fs::File::create(self.root.join("filler")).unwrap();
        while filler.write_all(&[0u8; 4096]).is_ok() {}
        while filler.write_all(&[0u8]).is_ok() {}
        let _ = filler.sync_all();
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.root).status();
    }
}

fn arg(path: &Path) -> &str {
    path.to_str().unwrap()
}

fn is_disk_full(message: &str) -> bool {
    message.contains("No space left on device") || message.contains("os error 28")
}

#[test]
fn a_full_disk_fails_every_save_clearly_and_keeps_the_previous_file() {
    let Some(disk) = SmallDisk::mount(512) else {
        eprintln!("skipped: cannot mount a tmpfs here (needs root)");
        return;
    };
    let root = &disk.root;
    // The previous versions, written while there was room.
    let data = tempfile::tempdir().unwrap();
    let scenes = data.path().join("scenes");
    Command::cargo_bin("psvmark").unwrap().args(["synth", "--out", arg(&scenes), "--count", "2", "--size", "96"]).assert().success();
    let labels_path = root.join("labels/a.json");
    let mut labels = LabelFile::new("../images/a.png", 96, 96);
    labels.push_region("white_solid", vec![[1.0, 1.0], [9.0, 1.0], [9.0, 90.0]]);
    labels.save(&labels_path).unwrap();
    let report = root.join("report.json");
    let run_report = || Command::cargo_bin("psvmark").unwrap().args(["report", "--labels", arg(&scenes), "--pred", arg(&scenes.join("masks")), "--out", arg(&report)]).output().unwrap();
    assert!(run_report().status.success());
    let mask_path = root.join("predictions/a.png");
    psvmark::formats::mask_png::write_mask(&mask_path, &image::GrayImage::new(96, 96)).unwrap();
    let config = ModelConfig { arch: Architecture::VhHfcn, vh_kernel: 3, width: None, channels: Some([2, 2, 4, 4, 4]), input_scale: 1.0, ..Default::default() };
    let info = CheckpointInfo { config: config.clone(), class_table_json: serde_json::to_string(&ClassTable::default()).unwrap(), metrics_json: "{}".into() };
    let model = SegmentationNet::new(&config, &Backend::Flex.device());
    let checkpoint = root.join("model.safetensors");
    save_checkpoint(&checkpoint, &model, &info).unwrap();
    let files = [&labels_path, &report, &mask_path, &checkpoint];
    let before: Vec<Vec<u8>> = files.iter().map(|path| std::fs::read(path).unwrap()).collect();

    disk.fill();
    labels.push_region("yellow_solid", vec![[20.0, 1.0], [29.0, 1.0], [29.0, 90.0]]);
    let error = labels.save(&labels_path).unwrap_err().to_string();
    assert!(error.contains("a.json") && is_disk_full(&error), "{error}");
    let out = run_report();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("report.json") && is_disk_full(&stderr), "{stderr}");
    let noise = image::GrayImage::from_fn(96, 96, |x, y| image::Luma([((x * 7 + y * 13) % 6) as u8]));
    let error = psvmark::formats::mask_png::write_mask(&mask_path, &noise).unwrap_err().to_string();
    assert!(error.contains("a.png") && is_disk_full(&error), "{error}");
    let error = format!("{:#}", save_checkpoint(&checkpoint, &SegmentationNet::new(&config, &Backend::Flex.device()), &info).unwrap_err());
    assert!(error.contains("model.safetensors") && is_disk_full(&error), "{error}");

    for (path, bytes) in files.iter().zip(&before) {
        assert!(std::fs::read(path).unwrap() == *bytes, "{} changed after a failed save", path.display());
    }
    let leftovers: Vec<String> = walk(root).into_iter().filter(|name| name.ends_with(".tmp")).collect();
    assert!(leftovers.is_empty(), "temp files left behind: {leftovers:?}");
}

fn walk(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .flat_map(|entry| if entry.path().is_dir() { walk(&entry.path()) } else { vec![entry.file_name().to_string_lossy().into_owned()] })
        .collect()
}
