//! The VH-HFCN model family: configuration, network, loss, checkpoints, inference, training.

pub mod augment;
pub mod average;
pub mod calibrate;
pub mod class_vote;
pub mod backend;
pub mod cache;
pub mod config;
pub mod kernels;
pub mod data;
pub mod data_parallel;
pub mod finetune;
pub mod infer;
pub mod labeling_loop;
pub mod levels;
pub mod loss;
pub mod network;
pub mod pixel_mask;
pub mod precision;
pub mod predict_folder;
pub mod pseudo_label;
pub mod row_alignment;
pub mod tensor_file;
pub mod train;
pub mod uncertainty;
pub mod weights;
pub mod widen;
