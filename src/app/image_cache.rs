//! Decoded images, with the neighbours of the current image decoded ahead on a
//! worker thread so that switching images is instant.

use egui::ColorImage;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::mpsc::{Receiver, Sender, channel};

/// Decoded images kept: the current one, its neighbours and a little history.
const CAPACITY: usize = 6;

pub type Decoded = Result<Arc<ColorImage>, String>;

pub struct ImageCache {
    requests: Sender<PathBuf>,
    results: Receiver<(PathBuf, Decoded)>,
    images: HashMap<PathBuf, Decoded>,
    /// Least recently used first.
    order: Vec<PathBuf>,
}

pub fn decode(path: &Path) -> Decoded {
    let rgb = crate::formats::image_file::read_rgb(path).map_err(|e| e.to_string())?;
    let size = [rgb.width() as usize, rgb.height() as usize];
    Ok(Arc::new(ColorImage::from_rgb(size, rgb.as_raw())))
}

/// `image` as the network sees it: an under-exposed image brightened and its colour cast
/// removed ([`crate::model::levels::level_under_exposed`]), any other as it is.
pub fn levelled(image: &ColorImage) -> ColorImage {
    let rgb: Vec<u8> = image.pixels.iter().flat_map(|c| [c.r(), c.g(), c.b()]).collect();
    let Some(mut rgb) = image::RgbImage::from_raw(image.size[0] as u32, image.size[1] as u32, rgb) else { return image.clone() };
    crate::model::levels::level_under_exposed(&mut rgb);
    ColorImage::from_rgb(image.size, rgb.as_raw())
}

impl Default for ImageCache {
    fn default() -> Self {
        let (requests, incoming) = channel::<PathBuf>();
        let (outgoing, results) = channel();
        std::thread::Builder::new()
            .name("psvmark-image-decoder".into())
            .spawn(move || {
                for path in incoming {
                    let decoded = decode(&path);
                    if outgoing.send((path, decoded)).is_err() {
                        break;
                    }
                }
            })
            .expect("spawning the image decoder thread");
        Self { requests, results, images: HashMap::new(), order: Vec::new() }
    }
}

impl ImageCache {
    /// The decoded image, decoding it now when it was not decoded ahead.
    pub fn get(&mut self, path: &Path) -> Decoded {
        self.collect_finished();
        let decoded = match self.images.get(path) {
            Some(decoded) => decoded.clone(),
            None => decode(path),
        };
        self.remember(path.to_path_buf(), decoded.clone());
        decoded
    }

    /// Asks the worker to decode `path` ahead of time.
    pub fn prefetch(&mut self, path: &Path) {
        self.collect_finished();
        if !self.images.contains_key(path) {
            // The worker only stops when the cache is dropped.
            let _ = self.requests.send(path.to_path_buf());
        }
    }

    fn collect_finished(&mut self) {
        while let Ok((path, decoded)) = self.results.try_recv() {
            self.remember(path, decoded);
        }
    }

    fn remember(&mut self, path: PathBuf, decoded: Decoded) {
        self.order.retain(|p| *p != path);
        self.order.push(path.clone());
        self.images.insert(path, decoded);
        while self.order.len() > CAPACITY {
            let oldest = self.order.remove(0);
            self.images.remove(&oldest);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_dark_image_is_shown_brightened_and_a_daylight_one_as_it_is() {
        let image = |value: u8| ColorImage::from_rgb([4, 2], &[value; 24]);
        let night = levelled(&image(30));
        assert!(night.pixels.iter().all(|c| c.r() > 90), "{:?}", night.pixels[0]);
        assert_eq!(levelled(&image(200)), image(200));
    }
}
