//! Integration tests of the model commands on tiny generated data and tiny models.

use assert_cmd::Command;
use serde_json::Value;
use std::path::{Path, PathBuf};

fn psvmark() -> Command {
    Command::cargo_bin("psvmark").unwrap()
}

fn arg(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// A 20-image synthetic dataset at 96 px and a tiny VH-HFCN config.
fn setup(dir: &Path) -> (PathBuf, PathBuf) {
    let data = dir.join("data");
    psvmark().args(["synth", "--out", arg(&data), "--count", "20", "--seed", "4", "--size", "96"]).assert().success();
    let config = dir.join("tiny.json");
    std::fs::write(&config, r#"{"arch":"vh-hfcn","vh_kernel":3,"vh_combine":"sum","channels":[2,2,4,4,4],"input_scale":1.0,"num_classes":6}"#).unwrap();
    (data, config)
}

/// A few steps of small batches: enough to train the tiny config through every code path.
const TINY_STEPS: [&str; 8] = ["--batch", "2", "--lr", "0.01", "--crop", "64", "--max-steps", "2"];

/// Trains the tiny config on `data` for one epoch of [`TINY_STEPS`] into `dir/run`; its last checkpoint.
fn trained_tiny_model(dir: &Path, data: &Path, config: &Path) -> PathBuf {
    let run = dir.join("run");
    let trained = psvmark().args(["train", "--data", arg(data), "--config", arg(config), "--out", arg(&run), "--epochs", "1"]).args(TINY_STEPS).output().unwrap();
    assert!(trained.status.success(), "{}", String::from_utf8_lossy(&trained.stderr));
    run.join("last.safetensors")
}

/// The PNG files in `dir` (beside them is the list of what psvmark wrote there).
fn png_files(dir: &Path) -> usize {
    std::fs::read_dir(dir).unwrap().filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "png")).count()
}

fn stderr_of(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap();
    assert!(!out.status.success(), "expected failure");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn train_infer_eval_resume_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let (data, config) = setup(dir.path());
    let run = dir.path().join("run");
    let train = |epochs: &str, resume: bool| {
        let mut cmd = psvmark();
        cmd.args(["train", "--data", arg(&data), "--config", arg(&config), "--out", arg(&run)])
            .args(["--epochs", epochs])
            .args(TINY_STEPS);
        if resume {
            cmd.arg("--resume");
        }
        cmd.output().unwrap()
    };
    let first = train("1", false);
    assert!(first.status.success(), "{}", String::from_utf8_lossy(&first.stderr));
    assert!(String::from_utf8_lossy(&first.stdout).contains("epoch 1: val mIoU"));
    assert!(run.join("last.safetensors").is_file() && run.join("best.safetensors").is_file());
    let resumed = train("2", true);
    assert!(resumed.status.success(), "{}", String::from_utf8_lossy(&resumed.stderr));
    let stdout = String::from_utf8_lossy(&resumed.stdout);
    assert!(stdout.contains("epoch 2: val mIoU") && !stdout.contains("epoch 1:"), "{stdout}");

    let model = run.join("last.safetensors");
    let pred = dir.path().join("pred");
    let order = dir.path().join("order.csv");
    let sure = dir.path().join("sure");
    psvmark().args(["infer", "--model", arg(&model), "--images", arg(&data), "--out", arg(&pred), "--overlay", "--uncertainty", arg(&order), "--sure", arg(&sure)]).assert().success();
    // --uncertainty: every image once, most uncertain first, each score in 0..=1
    let rows: Vec<(String, f64)> = std::fs::read_to_string(&order).unwrap().lines().skip(1).map(|line| {
        let (stem, score) = line.split_once(',').unwrap();
        (stem.to_string(), score.parse().unwrap())
    }).collect();
    assert_eq!(rows.len(), 20);
    assert!(rows.windows(2).all(|pair| pair[0].1 >= pair[1].1) && rows.iter().all(|(_, score)| (0.0..=1.0).contains(score)), "{rows:?}");
    assert_eq!(png_files(&pred), 20);
    assert!(pred.join("overlays/synth_000003.png").is_file());
    let mask = psvmark::formats::mask_png::read_mask(&pred.join("synth_000003.png")).unwrap();
    assert_eq!(mask.dimensions(), (96, 96));
    // --sure: a mask per image, its marking pixels a subset of the prediction's, same class.
    assert_eq!(png_files(&sure), 20);
    let sure_mask = psvmark::formats::mask_png::read_mask(&sure.join("synth_000003.png")).unwrap();
    assert!(sure_mask.pixels().zip(mask.pixels()).all(|(s, m)| s[0] == 0 || s[0] == m[0]));
    // Another input scale still gives masks at the image's own size; a bad one is refused.
    let rescaled = dir.path().join("rescaled");
    psvmark().args(["infer", "--model", arg(&model), "--images", arg(&data), "--out", arg(&rescaled), "--input-scale", "0.5"]).assert().success();
    assert_eq!(psvmark::formats::mask_png::read_mask(&rescaled.join("synth_000003.png")).unwrap().dimensions(), (96, 96));
    let err = stderr_of(psvmark().args(["infer", "--model", arg(&model), "--images", arg(&data), "--out", arg(&rescaled), "--input-scale", "0"]));
    assert!(err.contains("input_scale") || err.contains("input scale"), "{err}");

    // Mirror averaging (on by default) makes the masks of an image and of its mirror image
    // mirror each other exactly; --no-mirror runs each image once.
    let pair = dir.path().join("pair");
    std::fs::create_dir_all(&pair).unwrap();
    let image = image::open(data.join("images/synth_000003.jpg")).unwrap().to_rgb8();
    image.save(pair.join("a.png")).unwrap();
    image::imageops::flip_horizontal(&image).save(pair.join("b.png")).unwrap();
    let pair_pred = dir.path().join("pair_pred");
    psvmark().args(["infer", "--model", arg(&model), "--images", arg(&pair), "--out", arg(&pair_pred)]).assert().success();
    let read = |stem: &str| psvmark::formats::mask_png::read_mask(&pair_pred.join(format!("{stem}.png"))).unwrap();
    assert_eq!(image::imageops::flip_horizontal(&read("a")), read("b"));
    psvmark().args(["infer", "--model", arg(&model), "--images", arg(&pair), "--out", arg(&pair_pred), "--no-mirror"]).assert().success();
    // --entrance-lines gives lane paint on found entrance lines the slot class; layout refuses it
    psvmark().args(["infer", "--model", arg(&model), "--images", arg(&pair), "--out", arg(&pair_pred), "--entrance-lines"]).assert().success();
    assert_eq!(read("a").dimensions(), image.dimensions());
    let err = stderr_of(psvmark().args(["layout", "--model", arg(&model), "--images", arg(&pair), "--out", arg(&dir.path().join("lay")), "--entrance-lines"]));
    assert!(err.contains("--entrance-lines: layout finds slots and lanes on the network's classes at the input scale"), "{err}");
    let err = stderr_of(psvmark().args(["layout", "--model", arg(&model), "--images", arg(&pair), "--out", arg(&dir.path().join("lay")), "--scales", "three"]));
    assert!(err.contains("--scales: layout finds slots"), "{err}");
    psvmark().args(["layout", "--model", arg(&model), "--images", arg(&pair), "--out", arg(&dir.path().join("lay")), "--scales", "input"]).assert().success();
    // --all-flips averages over the four flips, so an upside-down copy's mask is the mask upside down
    image::imageops::flip_vertical(&image).save(pair.join("b.png")).unwrap();
    psvmark().args(["infer", "--model", arg(&model), "--images", arg(&pair), "--out", arg(&pair_pred), "--all-flips"]).assert().success();
    assert_eq!(image::imageops::flip_vertical(&read("a")), read("b"));
    // three-scale averaging keeps that symmetry and the image size
    psvmark().args(["infer", "--model", arg(&model), "--images", arg(&pair), "--out", arg(&pair_pred), "--all-flips", "--scales", "three"]).assert().success();
    assert_eq!(image::imageops::flip_vertical(&read("a")), read("b"));
    assert_eq!(read("a").dimensions(), image.dimensions());
    let err = stderr_of(psvmark().args(["infer", "--model", arg(&model), "--images", arg(&pair), "--out", arg(&pair_pred), "--all-flips", "--no-mirror"]));
    assert!(err.contains("cannot be used with"), "{err}");

    let report = dir.path().join("eval.json");
    let out = psvmark().args(["eval", "--model", arg(&model), "--data", arg(&data), "--out", arg(&report)]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(table.contains("| model | background | parking_slot |") && table.contains("| pacc | mIoU |"), "{table}");
    let json: Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(json["summary"]["images"], 6, "the test split of 20 is 6 images");

    // widening doubles the channels and keeps the scores
    let wide = dir.path().join("wide.safetensors");
    let out = psvmark().args(["widen", "--model", arg(&model), "--out", arg(&wide)]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("[\n    4,\n    4,\n    8,"), "{}", String::from_utf8_lossy(&out.stdout));
    let wide_report = dir.path().join("wide.json");
    psvmark().args(["eval", "--model", arg(&wide), "--data", arg(&data), "--out", arg(&wide_report)]).assert().success();
    let wide_json: Value = serde_json::from_str(&std::fs::read_to_string(&wide_report).unwrap()).unwrap();
    let miou = |json: &Value| json["summary"]["miou"].as_f64().unwrap();
    assert!((miou(&wide_json) - miou(&json)).abs() < 0.01, "{} vs {}", miou(&wide_json), miou(&json));
    // so does widening only the coarsest stage (with the VH-stage); a stage that is not one is refused
    let late = dir.path().join("late.safetensors");
    let out = psvmark().args(["widen", "--model", arg(&model), "--out", arg(&late), "--stages", "4"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let late_report = dir.path().join("late.json");
    psvmark().args(["eval", "--model", arg(&late), "--data", arg(&data), "--out", arg(&late_report)]).assert().success();
    let late_json: Value = serde_json::from_str(&std::fs::read_to_string(&late_report).unwrap()).unwrap();
    assert!((miou(&late_json) - miou(&json)).abs() < 0.01, "{} vs {}", miou(&late_json), miou(&json));
    let err = stderr_of(psvmark().args(["widen", "--model", arg(&model), "--out", arg(&late), "--stages", "2,5"]));
    assert!(err.contains("5 is not a stage"), "{err}");

    // half precision halves the file; eval reads it and scores as the f32 model does
    let half = dir.path().join("half.safetensors");
    let out = psvmark().args(["precision", "--model", arg(&model), "--out", arg(&half)]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("in F16"), "{}", String::from_utf8_lossy(&out.stdout));
    // (a tiny model: the metadata is much of the file, so only smaller is checked here)
    assert!(std::fs::metadata(&half).unwrap().len() < std::fs::metadata(&model).unwrap().len());
    let half_report = dir.path().join("half.json");
    psvmark().args(["eval", "--model", arg(&half), "--data", arg(&data), "--out", arg(&half_report)]).assert().success();
    let half_json: Value = serde_json::from_str(&std::fs::read_to_string(&half_report).unwrap()).unwrap();
    assert!((miou(&half_json) - miou(&json)).abs() < 0.01, "{} vs {}", miou(&half_json), miou(&json));
    let err = stderr_of(psvmark().args(["precision", "--model", arg(&data.join("splits/val.txt")), "--out", arg(&half)]));
    assert!(err.contains("val.txt") && err.contains("safetensors"), "{err}");

    // averaging two snapshots of the run gives a checkpoint that eval takes
    let mean = dir.path().join("mean.safetensors");
    let out = psvmark().args(["average", arg(&run.join("best.safetensors")), arg(&model), "--out", arg(&mean)]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("the mean of 2 checkpoints"));
    psvmark().args(["eval", "--model", arg(&mean), "--data", arg(&data), "--out", arg(&dir.path().join("mean.json"))]).assert().success();
    let err = stderr_of(psvmark().args(["average", arg(&model), arg(&wide), "--out", arg(&mean)]));
    assert!(err.contains("wide.safetensors") && err.contains("config"), "{err}");

    // calibrate on the val split: a table per class, the chosen offsets folded in and recorded
    let calibrated = dir.path().join("calibrated.safetensors");
    let out = psvmark().args(["calibrate", "--model", arg(&model), "--data", arg(&data), "--out", arg(&calibrated)]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(table.contains("| (none) |") && table.contains("| parking_slot |") && table.contains("| all together |") && table.contains("val mIoU"), "{table}");
    let info = psvmark::model::weights::read_checkpoint_info(&calibrated).unwrap();
    let metrics: Value = serde_json::from_str(&info.metrics_json).unwrap();
    let sweep = &metrics["calibration"]["last_sweep"];
    assert_eq!(sweep["images"], 2, "the val split of 20 is 2 images");
    assert!(sweep["miou_after"].as_f64().unwrap() >= sweep["miou_before"].as_f64().unwrap());
    psvmark().args(["eval", "--model", arg(&calibrated), "--data", arg(&data), "--out", arg(&report)]).assert().success();
    let err = stderr_of(psvmark().args(["calibrate", "--model", arg(&model), "--data", arg(&dir.path().join("nowhere")), "--out", arg(&calibrated)]));
    assert!(err.contains("nowhere"), "{err}");
    let err = stderr_of(psvmark().args(["calibrate", "--model", arg(&model), "--data", arg(&data), "--out", arg(&calibrated), "--scales", "coarser"]));
    assert!(err.contains("--scales: calibrate fits the logit offsets"), "{err}");
    let err = stderr_of(psvmark().args(["calibrate", "--model", arg(&model), "--data", arg(&data), "--out", arg(dir.path())]));
    assert!(err.contains("is a folder"), "{err}");
}

#[test]
fn bad_model_inputs_get_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let (data, config) = setup(dir.path());
    let pred = dir.path().join("pred");

    let truncated = dir.path().join("truncated.safetensors");
    std::fs::write(&truncated, b"\x40\x00\x00\x00\x00\x00\x00\x00{\"__metadata__\":").unwrap();
    let err = stderr_of(psvmark().args(["infer", "--model", arg(&truncated), "--images", arg(&data), "--out", arg(&pred)]));
    assert!(err.contains("truncated.safetensors"), "{err}");
    // With no --model, the default model comes from $PSVMARK_ASSETS when that folder has one.
    let assets = dir.path().join("installed-assets");
    std::fs::create_dir_all(assets.join("models")).unwrap();
    std::fs::copy(&truncated, assets.join("models/default.safetensors")).unwrap();
    let err = stderr_of(psvmark().env(psvmark::assets::ASSETS_ENV, &assets).args(["infer", "--images", arg(&data), "--out", arg(&pred)]));
    assert!(err.contains("installed-assets/models/default.safetensors"), "{err}");

    let foreign = dir.path().join("foreign.bin");
    std::fs::write(&foreign, b"PK\x03\x04 this is a zip file, not a model").unwrap();
    let err = stderr_of(psvmark().args(["infer", "--model", arg(&foreign), "--images", arg(&data), "--out", arg(&pred)]));
    assert!(err.contains("foreign.bin"), "{err}");

    let bad_config = dir.path().join("bad.json");
    std::fs::write(&bad_config, r#"{"arch":"unet","vh_kernel":9,"vh_combine":"sum","width":0.1,"input_scale":0.5,"num_classes":6}"#).unwrap();
    let err = stderr_of(psvmark().args(["train", "--data", arg(&data), "--config", arg(&bad_config), "--out", arg(&dir.path().join("r"))]));
    assert!(err.contains("bad.json") && err.contains("unet"), "{err}");

    let err = stderr_of(psvmark().args(["train", "--data", arg(&data), "--config", arg(&config), "--out", arg(&dir.path().join("r"))]).args(["--lr-schedule", "cosine", "--lr-final", "NaN"]));
    assert!(err.contains("--lr-final"), "{err}");
    let err = stderr_of(psvmark().args(["train", "--data", arg(&data), "--config", arg(&config), "--out", arg(&dir.path().join("r"))]).args(["--lr-schedule", "step"]));
    assert!(err.contains("step") && err.contains("cosine"), "{err}");
    let err = stderr_of(psvmark().args(["train", "--data", arg(&data), "--config", arg(&config), "--out", arg(&dir.path().join("r"))]).args(["--pre-output-weight=-1"]));
    assert!(err.contains("--pre-output-weight"), "{err}");

    let err = stderr_of(psvmark().args(["train", "--data", arg(&data), "--config", arg(&config), "--out", arg(&dir.path().join("r"))]).args(["--repeat", "elsewhere=2"]));
    assert!(err.contains("--repeat elsewhere") && err.contains("not one of the --data folders"), "{err}");
    let err = stderr_of(psvmark().args(["train", "--data", arg(&data), "--config", arg(&config), "--out", arg(&dir.path().join("r"))]).arg("--repeat").arg(format!("{}=0", data.display())));
    assert!(err.contains("N must be a whole number >= 1"), "{err}");
    let err = stderr_of(psvmark().args(["train", "--data", arg(&data), "--config", arg(&config), "--out", arg(&dir.path().join("r"))]).args(["--devices", "3", "--batch", "2"]));
    assert!(err.contains("3 devices need a batch of at least 3 images"), "{err}");

    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let err = stderr_of(psvmark().args(["train", "--data", arg(&empty), "--config", arg(&config), "--out", arg(&dir.path().join("r"))]));
    assert!(err.contains("no images"), "{err}");
    let err = stderr_of(psvmark().args(["infer", "--images", arg(&empty), "--out", arg(&pred), "--model", arg(&truncated)]));
    assert!(err.contains("truncated.safetensors"), "{err}");
}

/// Models learn one ground scale and run images of another at the input scale that shows
/// them the ground at that resolution: stated in dataset.json, given with --cm-per-px, or
/// estimated; a model trained on a dataset records the scale it learnt.
#[test]
fn models_run_each_dataset_at_its_ground_scale() {
    let dir = tempfile::tempdir().unwrap();
    let (data, config) = setup(dir.path());
    let run = dir.path().join("run");
    let out = psvmark().args(["train", "--data", arg(&data), "--config", arg(&config), "--out", arg(&run)]).args(["--epochs", "1", "--batch", "2", "--crop", "64", "--max-steps", "1"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(stdout.contains("at 10.417 cm per pixel"), "96 px views of 10 m: {stdout}");
    // --repeat lists a dataset's train images that many times an epoch; this run also
    // trains on two devices (burn's multi-device step; the CPU's one device twice).
    let images = |stdout: &str| stdout.split_whitespace().skip_while(|w| *w != "training").nth(1).and_then(|n| n.parse::<usize>().ok()).unwrap();
    let repeated = psvmark().args(["train", "--data", arg(&data), "--config", arg(&config), "--out", arg(&dir.path().join("repeated"))]).arg("--repeat").arg(format!("{}=3", data.display())).args(["--epochs", "1", "--batch", "2", "--crop", "64", "--max-steps", "1", "--devices", "2"]).output().unwrap();
    assert!(repeated.status.success(), "{}", String::from_utf8_lossy(&repeated.stderr));
    assert!(String::from_utf8_lossy(&repeated.stdout).contains("(Flex x 2,"), "{}", String::from_utf8_lossy(&repeated.stdout));
    assert!(dir.path().join("repeated/last.safetensors").exists());
    assert_eq!(images(&String::from_utf8_lossy(&repeated.stdout)), 3 * images(&stdout));
    let model = run.join("last.safetensors");
    let info = psvmark::model::weights::read_checkpoint_info(&model).unwrap();
    assert!((info.config.cm_per_px.unwrap() - 1000.0 / 96.0).abs() < 1e-9);

    let infer = |extra: &[&str]| {
        let out = psvmark().args(["infer", "--model", arg(&model), "--images", arg(&data), "--out", arg(&dir.path().join("pred")), "--no-mirror"]).args(extra).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let estimated = infer(&[]);
    assert!(estimated.contains("10.417 cm per pixel (estimated") && estimated.contains("input scale 1.000"), "{estimated}");
    std::fs::write(data.join("dataset.json"), r#"{"format":"psvmark.dataset","version":1,"cm_per_px":5.2083}"#).unwrap();
    let stated = infer(&[]);
    assert!(stated.contains("5.208 cm per pixel (from dataset.json)") && stated.contains("input scale 0.500"), "{stated}");
    let given = infer(&["--cm-per-px", "20"]);
    assert!(given.contains("20.000 cm per pixel (as given)") && given.contains("input scale 1.920"), "{given}");
    let err = stderr_of(psvmark().args(["infer", "--model", arg(&model), "--images", arg(&data), "--out", arg(&dir.path().join("pred")), "--cm-per-px", "0"]));
    assert!(err.contains("outside 0.1..20"), "{err}");

    // Two datasets score as one set, each at its own scale; one name in both is refused.
    let other = dir.path().join("other");
    psvmark().args(["synth", "--out", arg(&other), "--count", "4", "--seed", "9", "--size", "96"]).assert().success();
    let report = dir.path().join("both.json");
    let out = psvmark().args(["eval", "--model", arg(&model), "--data", arg(&data), "--data", arg(&other), "--split", "all", "--out", arg(&report)]).output().unwrap();
    assert!(!out.status.success(), "both name their scenes synth_00000x");
    assert!(String::from_utf8_lossy(&out.stderr).contains("has the name of an image of another dataset"), "{}", String::from_utf8_lossy(&out.stderr));
    for entry in std::fs::read_dir(other.join("images")).unwrap() {
        let path = entry.unwrap().path();
        let renamed = path.with_file_name(format!("other_{}", path.file_name().unwrap().to_string_lossy()));
        std::fs::rename(&path, renamed).unwrap();
    }
    let labels: Vec<_> = std::fs::read_dir(other.join("labels")).unwrap().map(|e| e.unwrap().path()).collect();
    for path in labels {
        std::fs::rename(&path, path.with_file_name(format!("other_{}", path.file_name().unwrap().to_string_lossy()))).unwrap();
    }
    std::fs::remove_dir_all(other.join("splits")).unwrap();
    // Polygon labels and index masks are not scored together.
    let masks_only = dir.path().join("masks_only");
    std::fs::create_dir_all(&masks_only).unwrap();
    std::fs::rename(data.join("images"), masks_only.join("images")).unwrap();
    std::fs::rename(data.join("masks"), masks_only.join("masks")).unwrap();
    let err = stderr_of(psvmark().args(["eval", "--model", arg(&model), "--data", arg(&masks_only), "--data", arg(&other), "--split", "all", "--out", arg(&report)]));
    assert!(err.contains("index masks") && err.contains("polygon label files"), "{err}");
    std::fs::rename(masks_only.join("images"), data.join("images")).unwrap();
    std::fs::rename(masks_only.join("masks"), data.join("masks")).unwrap();
    let out = psvmark().args(["eval", "--model", arg(&model), "--data", arg(&data), "--data", arg(&other), "--split", "all", "--out", arg(&report)]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(stdout.contains("24 images of the all split"), "{stdout}");
    // Each dataset also gets a row of its own, with the scores it gets alone.
    let row = |stdout: &str, name: &str| stdout.lines().find(|line| line.starts_with(&format!("| {name} |"))).map(|line| line[name.len() + 3..].to_string());
    assert!(row(&stdout, "last: data").is_some(), "{stdout}");
    let alone = psvmark().args(["eval", "--model", arg(&model), "--data", arg(&other), "--split", "all", "--out", arg(&dir.path().join("other.json"))]).output().unwrap();
    assert!(alone.status.success(), "{}", String::from_utf8_lossy(&alone.stderr));
    let alone = String::from_utf8_lossy(&alone.stdout).into_owned();
    assert!(row(&alone, "last: other").is_none(), "one dataset, one row: {alone}");
    assert_eq!(row(&stdout, "last: other"), row(&alone, "last"), "{stdout}\n{alone}");
}

#[test]
fn predictions_never_replace_their_inputs_and_bad_runs_stop_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let (data, config) = setup(dir.path());
    // The default model runs these 96 px views as if they were PSV images.
    std::fs::write(data.join("dataset.json"), r#"{"format":"psvmark.dataset","version":1,"cm_per_px":1}"#).unwrap();
    let model = psvmark::assets::default_model_path();
    let masks_before = std::fs::read(data.join("masks/synth_000000.png")).unwrap();
    for out in [data.join("masks"), data.join("images"), data.join("labels")] {
        let err = stderr_of(psvmark().args(["infer", "--model", arg(&model), "--images", arg(&data), "--out", arg(&out), "--no-mirror"]));
        assert!(err.contains("holds the inputs"), "{err}");
    }
    let err = stderr_of(psvmark().args(["eval", "--model", arg(&model), "--data", arg(&data), "--pred-out", arg(&data.join("masks")), "--no-mirror", "--out", arg(&dir.path().join("e.json"))]));
    assert!(err.contains("holds the inputs"), "{err}");
    assert_eq!(std::fs::read(data.join("masks/synth_000000.png")).unwrap(), masks_before);

    // A run whose loss turns NaN stops with an error and saves no checkpoint of it.
    let run = dir.path().join("diverged");
    let err = stderr_of(psvmark().args(["train", "--data", arg(&data), "--config", arg(&config), "--out", arg(&run)]).args(["--epochs", "1", "--max-steps", "3", "--batch", "2", "--crop", "32", "--lr", "1e30"]));
    assert!(err.contains("diverged") && err.contains("epoch 1, step"), "{err}");
    assert!(!run.join("last.safetensors").exists() && !run.join("best.safetensors").exists());
    for flag in ["--batch", "--epochs", "--max-steps"] {
        let err = stderr_of(psvmark().args(["train", "--data", arg(&data), "--config", arg(&config), "--out", arg(&dir.path().join("r")), flag, "0"]));
        assert!(err.contains(flag), "{err}");
    }
    assert!(!dir.path().join("r").exists(), "a refused run leaves no folder");
    let err = stderr_of(psvmark().args(["train", "--data", arg(&data), "--config", arg(&config), "--out", arg(&dir.path().join("r")), "--resume"]));
    assert!(err.contains("nothing to resume"), "{err}");
    assert!(!dir.path().join("r").exists(), "nor does a resume of nothing");
    // A broken training label is found before the first step, not when the epoch reaches it.
    let label = data.join("labels/synth_000001.json");
    let original = std::fs::read(&label).unwrap();
    std::fs::write(&label, b"{\"format\": ").unwrap();
    let err = stderr_of(psvmark().args(["train", "--data", arg(&data), "--config", arg(&config), "--out", arg(&dir.path().join("r")), "--max-steps", "1"]));
    assert!(err.contains("training sample") && err.contains("synth_000001.json: invalid JSON"), "{err}");
    assert!(!dir.path().join("r").exists());
    let output = psvmark().args(["eval", "--model", arg(&model), "--data", arg(&data), "--split", "all", "--no-mirror", "--out", arg(&dir.path().join("e.json"))]).output().unwrap();
    assert_eq!(output.status.code(), Some(1), "a label that cannot be read cannot be scored: {output:?}");
    assert!(String::from_utf8_lossy(&output.stderr).contains("synth_000001.json: invalid JSON"), "{output:?}");
    std::fs::write(&label, original).unwrap();

    // A broken image is named: `infer` skips it and writes the others (exit code 1), `eval`
    // writes no report, since a score without it would pass for the split's.
    let broken = data.join("images/synth_000018.png");
    let noise = image::RgbImage::from_fn(96, 96, |x, y| image::Rgb([(x * 37 % 256) as u8, (y * 91 % 256) as u8, ((x * y) % 251) as u8]));
    noise.save(&broken).unwrap();
    let bytes = std::fs::read(&broken).unwrap();
    std::fs::write(&broken, &bytes[..bytes.len() / 2]).unwrap(); // the header survives, the pixels are cut off
    std::fs::remove_file(data.join("images/synth_000018.jpg")).unwrap();
    let pred = dir.path().join("pred_with_a_broken_image");
    let output = psvmark().args(["infer", "--model", arg(&model), "--images", arg(&data), "--out", arg(&pred), "--no-mirror"]).output().unwrap();
    assert_eq!(output.status.code(), Some(1), "{output:?}");
    assert!(String::from_utf8_lossy(&output.stderr).contains("skipped") && String::from_utf8_lossy(&output.stderr).contains("synth_000018.png"), "{output:?}");
    assert_eq!(png_files(&pred), 19);
    assert!(!pred.join("synth_000018.png").exists());
    let report = dir.path().join("e.json");
    let output = psvmark().args(["eval", "--model", arg(&model), "--data", arg(&data), "--split", "all", "--no-mirror", "--out", arg(&report)]).output().unwrap();
    assert_eq!(output.status.code(), Some(1), "an unreadable input file, as in report: {output:?}");
    let err = String::from_utf8_lossy(&output.stderr);
    assert!(err.contains("synth_000018.png") && err.contains("no report written"), "{err}");
    assert!(!report.exists());

    // An image of another size than its label is named before the model runs.
    let image = data.join("images/synth_000019.jpg");
    image::RgbImage::new(48, 80).save(&image).unwrap();
    let err = stderr_of(psvmark().args(["eval", "--model", arg(&model), "--data", arg(&data), "--split", "all", "--no-mirror", "--out", arg(&dir.path().join("e.json"))]));
    assert!(err.contains("synth_000019.jpg is 48x80 but its label") && err.contains("96x96"), "{err}");
    // A split that lists a missing image is an error, not a smaller split.
    std::fs::write(data.join("splits/test.txt"), "synth_000001\nghost\n").unwrap();
    let err = stderr_of(psvmark().args(["eval", "--model", arg(&model), "--data", arg(&data), "--no-mirror", "--out", arg(&dir.path().join("e.json"))]));
    assert!(err.contains("test.txt: lists `ghost`"), "{err}");
}

#[test]
fn layout_runs_the_default_model_on_images() {
    let dir = tempfile::tempdir().unwrap();
    let (data, _) = setup(dir.path());
    let out = dir.path().join("layout");
    psvmark()
        .args(["layout", "--images", arg(&data), "--out", arg(&out), "--overlay", "--no-mirror", "--input-scale", "0.5"])
        .assert()
        .success();
    let stems = std::fs::read_dir(data.join("images")).unwrap().count();
    let files: Vec<PathBuf> = std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|e| e == "json")).collect();
    assert_eq!(files.len(), stems);
    let file: Value = serde_json::from_str(&std::fs::read_to_string(&files[0]).unwrap()).unwrap();
    assert_eq!(file["format"], "psvmark.layout");
    assert!(file["slots"].is_array() && file["lanes"].is_array());
    assert_eq!(png_files(&out.join("overlays")), stems);
}

#[test]
fn shipped_config_file_matches_the_default_model() {
    let model = psvmark::assets::default_model_path();
    let info = psvmark::model::weights::read_checkpoint_info(&model).unwrap();
    let shipped = psvmark::model::config::ModelConfig::from_json_file(model.with_extension("json")).unwrap();
    assert_eq!(info.config, shipped, "assets/models/default.json is the default model's config");
}

#[test]
fn ablate_trains_the_family_and_prints_the_papers_tables_from_any_folder() {
    let dir = tempfile::tempdir().unwrap();
    let (data, _) = setup(dir.path());
    let out = dir.path().join("ablation");
    // From another working folder: the default base config is built in, not a relative path.
    let output = psvmark()
        .current_dir(dir.path())
        .args(["ablate", "--data", arg(&data), "--out", arg(&out), "--steps", "1", "--batch", "1", "--crop", "64", "--test-images", "2"])
        .output()
        .unwrap();
    assert!(output.status.success(), "{output:?}");
    let stdout = String::from_utf8_lossy(&output.stdout);
    for row in ["v3h3", "v11h11", "conv+", "concat", "FCN", "FCCN", "HFCN"] {
        assert!(stdout.contains(&format!("| {row} |")), "{row} missing from {stdout}");
    }
    assert!(out.join("ablation.md").is_file());
}

/// Training killed with SIGKILL at moments spread over a run (in steps, between epochs,
/// while checkpoints and resume files are written) always leaves complete files: the
/// resume state names a pair of weights and moments that exist, every checkpoint on disk
/// loads, and `train --resume` (or a fresh start, when no epoch finished) ends with the
/// checkpoint an uninterrupted run of the same seed writes: the same tensors bit for bit and
/// the same metadata (safetensors writes its metadata keys in hash order, so not the same bytes).
#[test]
fn training_killed_at_any_moment_resumes_to_the_uninterrupted_result() {
    let dir = tempfile::tempdir().unwrap();
    let (data, config) = setup(dir.path());
    let train_args = |run: &Path| -> Vec<String> {
        ["train", "--data", arg(&data), "--config", arg(&config), "--out", arg(run)]
            .into_iter()
            .chain(["--epochs", "8", "--seed", "11"])
            .chain(TINY_STEPS)
            .map(String::from)
            .collect()
    };
    let whole = dir.path().join("whole");
    let out = psvmark().args(train_args(&whole)).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    let killed = dir.path().join("killed");
    let state = killed.join("resume/state.json");
    let binary = assert_cmd::cargo::cargo_bin("psvmark");
    let (mut kills, mut delay_ms) = (0, 40u64);
    loop {
        let mut command = std::process::Command::new(&binary);
        command.args(train_args(&killed)).stdout(std::process::Stdio::null()).stderr(std::process::Stdio::null());
        if state.is_file() {
            command.arg("--resume");
        }
        let mut child = command.spawn().unwrap();
        std::thread::sleep(std::time::Duration::from_millis(delay_ms));
        match child.try_wait().unwrap() {
            Some(status) if status.success() => break,
            Some(status) => panic!("training failed on its own after {kills} kills ({status}); run it by hand to see why"),
            None => {}
        }
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        kills += 1;
        // What a crash leaves: a state naming a complete pair, checkpoints that load.
        if state.is_file() {
            let saved: Value = serde_json::from_str(&std::fs::read_to_string(&state).unwrap()).expect("state.json is complete");
            let epoch = saved["epochs_completed"].as_u64().unwrap();
            for file in [format!("model-{epoch}.bpk"), format!("optimizer-{epoch}.bpk")] {
                assert!(killed.join("resume").join(&file).is_file(), "state.json names epoch {epoch} but {file} is missing");
            }
        }
        for checkpoint in ["last.safetensors", "best.safetensors"].map(|name| killed.join(name)).iter().filter(|path| path.exists()) {
            let device = psvmark::model::backend::Backend::Flex.device();
            psvmark::model::weights::load_checkpoint(checkpoint, &device).unwrap_or_else(|e| panic!("after kill {kills}: {e:#}"));
        }
        // Kill later each time (a prime step, so kills fall at ever other points of an epoch).
        delay_ms += 37;
        assert!(kills < 200, "training never finished between kills");
    }
    assert!(kills >= 3, "only {kills} kills: the run finished too soon to test anything");
    for name in ["last.safetensors", "best.safetensors"] {
        let (a, b) = (std::fs::read(whole.join(name)).unwrap(), std::fs::read(killed.join(name)).unwrap());
        let (a, b) = (safetensors::SafeTensors::deserialize(&a).unwrap(), safetensors::SafeTensors::deserialize(&b).unwrap());
        let sorted_names = |file: &safetensors::SafeTensors| {
            let mut names: Vec<String> = file.names().into_iter().map(String::from).collect();
            names.sort();
            names
        };
        assert_eq!(sorted_names(&a), sorted_names(&b));
        for tensor in &sorted_names(&a) {
            assert!(a.tensor(tensor).unwrap().data() == b.tensor(tensor).unwrap().data(), "{name}: {tensor} after {kills} kills differs from the uninterrupted run's");
        }
        // The same metadata (metrics of the same epoch), in whatever order the keys were written.
        let metadata = |bytes: &[u8]| safetensors::SafeTensors::read_metadata(bytes).unwrap().1.metadata().clone();
        let (a, b) = (std::fs::read(whole.join(name)).unwrap(), std::fs::read(killed.join(name)).unwrap());
        assert_eq!(metadata(&a), metadata(&b), "{name}");
    }
}

#[test]
fn pseudo_labels_of_unlabelled_images_train_a_model_and_leave_the_validation_set_out() {
    let dir = tempfile::tempdir().unwrap();
    let (data, config) = setup(dir.path());
    let model = trained_tiny_model(dir.path(), &data, &config);
    // The "unlabelled" images: the dataset's images folder; a validation set labels 3 of them.
    let validation = dir.path().join("validation");
    std::fs::create_dir_all(validation.join("labels")).unwrap();
    for stem in ["synth_000000", "synth_000001", "synth_000002"] {
        std::fs::copy(data.join(format!("labels/{stem}.json")), validation.join(format!("labels/{stem}.json"))).unwrap();
    }
    let pseudo = dir.path().join("pseudo-set");
    let output = psvmark()
        .args(["pseudo-label", "--model", arg(&model), "--images", arg(&data.join("images")), "--out", arg(&pseudo)])
        .args(["--except", arg(&validation), "--min-probability", "0.5", "--cm-per-px", "1.0"])
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(stdout.contains("pseudo-labelled 17 images") && stdout.contains("(3 left out)"), "{stdout}");
    assert_eq!(png_files(&pseudo.join("pseudo")), 17);
    assert!(!pseudo.join("pseudo/synth_000000.png").exists(), "a validation image is never pseudo-labelled");
    let train_split = std::fs::read_to_string(pseudo.join("splits/train.txt")).unwrap();
    assert_eq!(train_split.lines().filter(|l| !l.is_empty()).count(), 17);
    // Training takes the pseudo-labels (with the labelled set beside them) without complaint.
    let again = psvmark()
        .args(["train", "--data", arg(&pseudo), "--data", arg(&data), "--config", arg(&config), "--out", arg(&dir.path().join("self-trained"))])
        .args(["--init", arg(&model), "--epochs", "1"])
        .args(TINY_STEPS)
        .output()
        .unwrap();
    assert!(again.status.success(), "{}", String::from_utf8_lossy(&again.stderr));
    assert!(String::from_utf8_lossy(&again.stdout).contains("training 29 images"), "{}", String::from_utf8_lossy(&again.stdout));
    // Evaluation never scores a model on its own guesses: the pseudo set has no truth for it.
    let eval = psvmark().args(["eval", "--model", arg(&model), "--data", arg(&pseudo), "--split", "train", "--out", arg(&dir.path().join("r.json"))]).output().unwrap();
    assert!(!eval.status.success());
}

/// Marks every label of `data` accepted, as a reviewer would after checking them.
fn accept_all(data: &Path) {
    for entry in std::fs::read_dir(data.join("labels")).unwrap() {
        let path = entry.unwrap().path();
        let mut labels: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        labels["review"]["status"] = "accepted".into();
        std::fs::write(&path, labels.to_string()).unwrap();
    }
}

#[test]
fn finetune_blends_the_last_epoch_into_the_start_model_or_keeps_the_best_epoch() {
    let dir = tempfile::tempdir().unwrap();
    let (data, config) = setup(dir.path());
    let base = trained_tiny_model(dir.path(), &data, &config);
    let finetune = |out: &Path, extra: &[&str]| {
        psvmark()
            .args(["finetune", "--data", arg(&data), "--model", arg(&base), "--out", arg(out)])
            .args(["--epochs", "2", "--batch", "2", "--lr", "0.01", "--crop", "64"])
            .args(extra)
            .output()
            .unwrap()
    };
    let metrics = |model: &Path| -> Value { serde_json::from_str(&psvmark::model::weights::read_checkpoint_info(model).unwrap().metrics_json).unwrap() };
    let message = String::from_utf8_lossy(&finetune(&dir.path().join("none.safetensors"), &[]).stderr).into_owned();
    assert!(message.contains("no finished labels"), "{message}");

    accept_all(&data);
    let blended = dir.path().join("blended.safetensors");
    let out = finetune(&blended, &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("2 epochs, the last epoch blended into the start model at 0.67 of it: val mIoU"), "{stdout}");
    let recorded = metrics(&blended);
    assert_eq!(recorded["finetune"]["kept"], "the last epoch blended into the start model");
    assert!(recorded["blended"]["tuned"].as_str().unwrap().ends_with("last.safetensors"));
    assert!(recorded["finetune"]["validation_miou"].is_number(), "{recorded}");

    let best = dir.path().join("best.safetensors");
    let out = finetune(&best, &["--start-share", "0"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("2 epochs, the best epoch ("), "{}", String::from_utf8_lossy(&out.stdout));
    let recorded = metrics(&best);
    assert_eq!(recorded["finetune"]["kept"], "the best epoch");
    assert!(recorded.get("blended").is_none());

    let message = String::from_utf8_lossy(&finetune(&dir.path().join("bad.safetensors"), &["--start-share", "1"]).stderr).into_owned();
    assert!(message.contains("start model's share must be in 0..1"), "{message}");
}

#[test]
fn adapt_moves_the_batch_norm_statistics_to_the_images_outside_val_and_test() {
    let dir = tempfile::tempdir().unwrap();
    let (data, config) = setup(dir.path());
    let base = trained_tiny_model(dir.path(), &data, &config);
    let adapted = dir.path().join("adapted.safetensors");
    let out = psvmark().args(["adapt", "--data", arg(&data), "--model", arg(&base), "--out", arg(&adapted)]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // synth's 6:1:3 splits of 20 images leave 12 outside val and test, 4 views each.
    assert!(String::from_utf8_lossy(&out.stdout).contains("mean over 12 images (48 network views)"), "{}", String::from_utf8_lossy(&out.stdout));
    let info = psvmark::model::weights::read_checkpoint_info(&adapted).unwrap();
    let metrics: Value = serde_json::from_str(&info.metrics_json).unwrap();
    assert_eq!(metrics["adapted"]["images"], 12);
    assert_eq!(metrics["adapted"]["keep_share"], 0.0);
    // The weights are the same and the statistics are not: the logits change.
    let logits = |model: &Path| {
        let device = burn::prelude::Device::flex();
        let (net, _) = psvmark::model::weights::load_checkpoint(model, &device).unwrap();
        let first = psvmark::dataset::Dataset::open(&data).unwrap().images.into_values().next().unwrap();
        let image = psvmark::formats::image_file::read_rgb(&first).unwrap();
        let input = psvmark::model::infer::images_to_tensor(&[image], &device);
        net.forward(input).logits.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
    };
    let gap = logits(&base).iter().zip(logits(&adapted)).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
    assert!(gap > 1e-3, "the adapted model's logits moved by {gap}");
    let message = stderr_of(psvmark().args(["adapt", "--data", arg(&data), "--model", arg(&base), "--out", arg(&adapted), "--keep", "1"]));
    assert!(message.contains("share must be in 0..1"), "{message}");
}
