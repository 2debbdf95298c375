//! Deterministic random numbers: the synthetic scenes, the training augmentation and
//! the order of training samples.
//!
//! A hand-written SplitMix64 instead of the `rand` crate: a seeded scene must stay
//! bit-identical forever, and `rand` may change its algorithms between versions.
//! Only integer arithmetic and basic float operations are used, so results do not
//! depend on the platform's libm either.

pub struct Rng {
    state: u64,
}

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng { state: seed }
    }

    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        mix64(self.state)
    }

    /// A generator for one item of a stream (the training augmentation of one image in one
    /// epoch), independent of the order items are drawn in.
    pub fn for_item(seed: u64, stream: u64, item: u64) -> Rng {
        let mut mixer = Rng::new(seed ^ stream.wrapping_mul(0xA24B_AED4_963E_E407));
        let salt = mixer.next_u64();
        Rng::new(salt ^ item.wrapping_mul(0x9FB2_1C65_1E98_DF25))
    }

    /// An independent generator, so that one part of the scene can change how many
    /// numbers it draws without shifting every part drawn after it.
    pub fn fork(&mut self) -> Rng {
        Rng::new(self.next_u64())
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Uniform integer in [lo, hi] (inclusive).
    pub fn int_range(&mut self, lo: i64, hi: i64) -> i64 {
        lo + (self.next_u64() % (hi - lo + 1) as u64) as i64
    }

    /// Approximately normal (Irwin-Hall sum of four uniforms): avoids ln/cos, whose
    /// last bits differ between platforms. Tails are bounded at +-3.5 sd.
    pub fn normal(&mut self, mean: f64, sd: f64) -> f64 {
        let sum: f64 = (0..4).map(|_| self.uniform()).sum();
        mean + sd * (sum - 2.0) * 3f64.sqrt()
    }

    pub fn chance(&mut self, probability: f64) -> bool {
        self.uniform() < probability
    }

    /// +1.0 or -1.0 with equal probability.
    pub fn sign(&mut self) -> f64 {
        if self.chance(0.5) { 1.0 } else { -1.0 }
    }

    pub fn choose<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.int_range(0, items.len() as i64 - 1) as usize]
    }

    /// In-place Fisher-Yates shuffle.
    pub fn shuffle<T>(&mut self, items: &mut [T]) {
        for i in (1..items.len()).rev() {
            items.swap(i, self.int_range(0, i as i64) as usize);
        }
    }

    /// Picks an item with probability proportional to its weight.
    pub fn choose_weighted<T: Copy>(&mut self, items: &[(T, f64)]) -> T {
        let total: f64 = items.iter().map(|(_, w)| w).sum();
        let mut target = self.uniform() * total;
        for &(item, weight) in items {
            if target < weight {
                return item;
            }
            target -= weight;
        }
        items[items.len() - 1].0
    }
}

/// SplitMix64 finaliser: a strong 64-bit mixing function (also the per-scene seeds).
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Stateless hash of a lattice point, uniform in [0, 1): per-pixel grain and
/// noise lattices without storing random tables.
pub fn hash_unit(x: i64, y: i64, seed: u64) -> f32 {
    let h = mix64(seed ^ mix64((x as u64).wrapping_mul(0x9E37_79B9) ^ (y as u64).rotate_left(32)));
    (h >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn item_streams_do_not_depend_on_draw_order() {
        let first = Rng::for_item(1, 2, 3).next_u64();
        let _ = Rng::for_item(1, 2, 4).next_u64();
        assert_eq!(Rng::for_item(1, 2, 3).next_u64(), first);
        assert_ne!(Rng::for_item(1, 2, 4).next_u64(), first);
        assert_ne!(Rng::for_item(1, 3, 3).next_u64(), first);
    }

    #[test]
    fn ranges_stay_in_bounds_and_shuffle_permutes() {
        let mut rng = Rng::new(42);
        assert!((0..1000).map(|_| rng.range(2.0, 3.0)).all(|v| (2.0..3.0).contains(&v)));
        assert!((0..1000).map(|_| rng.int_range(-2, 2)).all(|v| (-2..=2).contains(&v)));
        let mut items: Vec<u32> = (0..50).collect();
        rng.shuffle(&mut items);
        let mut sorted = items.clone();
        sorted.sort();
        assert_eq!(sorted, (0..50).collect::<Vec<_>>());
        assert_ne!(items, sorted);
    }
}
