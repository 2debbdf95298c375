//! Options shared by the commands that run a model: backend and mirror averaging.

use anyhow::Context;
use clap::Args;
use psvmark::model::backend::Backend;
use psvmark::model::infer::Predictor;
use psvmark::model::weights::CheckpointInfo;
use std::path::Path;

#[derive(Args)]
pub struct InferenceArgs {
    /// flex (default, fast) or ndarray
    #[arg(long, default_value = "flex")]
    pub backend: Backend,
    /// Run each image once instead of averaging its logits with its mirror image's (half the time)
    #[arg(long)]
    pub no_mirror: bool,
}

impl InferenceArgs {
    pub fn mirror_averaging(&self) -> bool {
        !self.no_mirror
    }

    pub fn load(&self, model: &Path) -> anyhow::Result<(Predictor, CheckpointInfo)> {
        let (predictor, info) = Predictor::from_checkpoint(model, self.backend.device())
            .with_context(|| format!("loading model {}", model.display()))?;
        Ok((predictor.with_mirror_averaging(self.mirror_averaging()), info))
    }
}
