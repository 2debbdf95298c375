//! Options shared by the commands that run a model: backend and flip averaging.

use clap::Args;
use psvmark::model::backend::Backend;
use psvmark::model::infer::{FlipAveraging, Predictor, ScaleAveraging};
use psvmark::model::weights::CheckpointInfo;
use std::path::Path;

#[derive(Args)]
pub struct InferenceArgs {
    /// flex (default, fast CPU), ndarray, or wgpu / cuda in a build with that feature
    #[arg(long, default_value = "flex")]
    pub backend: Backend,
    /// Run each image once instead of averaging its logits with its mirror image's (half the time)
    #[arg(long, conflicts_with = "all_flips")]
    pub no_mirror: bool,
    /// Average the logits over all four flips (mirrored, upside down, both): a quarter to
    /// half an mIoU point more than the mirror alone (default model: +0.28), twice its time
    #[arg(long)]
    pub all_flips: bool,
    /// Scale averaging of the pixel masks: `coarser` (default) also runs each image at 0.8x
    /// its input scale and averages the logits (default model: +1.2 mIoU points on the real
    /// validation set, +1.6 on unseen synthetic scenes, 1.6 times the time); `three` at 0.8x
    /// and 1.2x (+1.4 on the real set, three times the time); `input` the input scale alone.
    /// Slots and lanes are always found on the input scale's classes
    #[arg(long, value_name = "input|coarser|three")]
    pub scales: Option<ScaleAveraging>,
    /// Where a first pass finds the slot lines 10° or more off the image's axes, also run the
    /// image turned to put them on the axes and average the two (row alignment; twice the
    /// time on those images)
    #[arg(long)]
    pub align_rows: bool,
    /// Give lane-class paint on the entrance lines of the slots found in a prediction the
    /// slot class, as the labeling rule has it (the network calls broken entrance lines
    /// dashed lanes). Every mask already gives a marking's touching pieces its majority
    /// class, so this changes only pieces that touch no slot mark: on the real validation set
    /// its last white_dashed pixels (parking_slot +0.3 IoU points), on synthetic sets nothing
    #[arg(long)]
    pub entrance_lines: bool,
}

impl InferenceArgs {
    pub fn flip_averaging(&self) -> FlipAveraging {
        match (self.no_mirror, self.all_flips) {
            (true, _) => FlipAveraging::Off,
            (false, true) => FlipAveraging::AllFlips,
            (false, false) => FlipAveraging::Mirror,
        }
    }

    pub fn scales(&self) -> ScaleAveraging {
        self.scales.unwrap_or_default()
    }

    /// Refuses `--scales` (other than `input`) and `--entrance-lines` for `command`, which
    /// uses only the input scale's classes.
    pub fn refuse_pixel_mask_options(&self, command: &str, why: &str) -> anyhow::Result<()> {
        let scales = self.scales.filter(|&scales| scales != ScaleAveraging::Input).map(|_| "--scales");
        match [scales, self.entrance_lines.then_some("--entrance-lines")].into_iter().flatten().next() {
            Some(flag) => anyhow::bail!("{flag}: {command} {why}; it runs without {flag}"),
            None => Ok(()),
        }
    }

    pub fn load(&self, model: &Path) -> anyhow::Result<(Predictor, CheckpointInfo)> {
        // Its errors name the checkpoint already.
        let (predictor, info) = Predictor::from_checkpoint(model, self.backend.device())?;
        Ok((predictor.with_flip_averaging(self.flip_averaging()).with_scales(self.scales()).with_row_alignment(self.align_rows).with_entrance_lines(self.entrance_lines), info))
    }
}
