//! Seeds: [`LayoutSeed`] (which map) and [`EpisodeSeed`] (which map, which detector noise), and
//! the draws the world makes from them.
//!
//! Every random stream is a ChaCha8 generator whose 32-byte key is *written out*, not hashed:
//! `[domain, set, index, noise]` as four little-endian `u64`s, with `domain` naming the stream
//! (layout or detector) and `set` 1 for training, 2 for test and 3 for validation layouts. Two
//! different seeds therefore give two different keys, so the three layout streams are disjoint
//! by construction, whatever the indices, and the detector stream never replays a layout stream.
//!
//! Draws are built from `next_u64` here (as `msg::link` does) rather than with `rand`'s
//! distributions, so a `rand` upgrade cannot change a recorded layout.

use std::fmt;
use std::str::FromStr;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Domain word of the layout stream.
const DOMAIN_LAYOUT: u64 = 0x4c41_594f_5554; // "LAYOUT"
/// Domain word of the detector stream.
const DOMAIN_DETECTOR: u64 = 0x4445_5445_4354; // "DETECT"

/// Which layout: the `k`-th of the training, test or validation set. No two sets share a layout
/// stream (see the [module docs](self)). Training runs fly the training set, `lab eval` the
/// test set; the validation set (drawn like the training layouts, never trained on) is where
/// `lab train` chooses among its snapshots, so the test layouts stay unseen by every choice.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum LayoutSeed {
    /// Training layout `k`.
    Train(u64),
    /// Test (evaluation) layout `k`.
    Test(u64),
    /// Validation layout `k`.
    Validation(u64),
}

impl LayoutSeed {
    /// The set word of the key: 1 for training, 2 for test, 3 for validation.
    fn set(self) -> u64 {
        match self {
            LayoutSeed::Train(_) => 1,
            LayoutSeed::Test(_) => 2,
            LayoutSeed::Validation(_) => 3,
        }
    }

    /// The index inside its set.
    pub fn index(self) -> u64 {
        match self {
            LayoutSeed::Train(k) | LayoutSeed::Test(k) | LayoutSeed::Validation(k) => k,
        }
    }

    /// Whether it is a training layout.
    pub fn is_train(self) -> bool {
        matches!(self, LayoutSeed::Train(_))
    }

    /// The key of the layout stream.
    pub fn key(self) -> [u8; 32] {
        key([DOMAIN_LAYOUT, self.set(), self.index(), 0])
    }

    /// The layout generator's random stream.
    pub fn layout_rng(self) -> ChaCha8Rng {
        ChaCha8Rng::from_seed(self.key())
    }
}

impl fmt::Display for LayoutSeed {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LayoutSeed::Train(k) => write!(f, "train:{k}"),
            LayoutSeed::Test(k) => write!(f, "test:{k}"),
            LayoutSeed::Validation(k) => write!(f, "validation:{k}"),
        }
    }
}

/// A layout seed that did not parse (`train:<u64>`, `test:<u64>` or `validation:<u64>`
/// expected).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("layout seed {0:?} is not train:<k>, test:<k> or validation:<k>")]
pub struct ParseLayoutSeedError(pub String);

impl FromStr for LayoutSeed {
    type Err = ParseLayoutSeedError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let err = || ParseLayoutSeedError(s.to_owned());
        let (set, k) = s.split_once(':').ok_or_else(err)?;
        let k: u64 = k.parse().map_err(|_| err())?;
        match set {
            "train" => Ok(LayoutSeed::Train(k)),
            "test" => Ok(LayoutSeed::Test(k)),
            "validation" => Ok(LayoutSeed::Validation(k)),
            _ => Err(err()),
        }
    }
}

/// Everything random in one episode: the layout and the detector noise.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct EpisodeSeed {
    /// The map.
    pub layout: LayoutSeed,
    /// The detector's miss / false-alarm draws (any value; e.g. the run seed plus the episode).
    pub noise: u64,
}

impl EpisodeSeed {
    /// Layout `layout` with noise stream `noise`.
    pub fn new(layout: LayoutSeed, noise: u64) -> Self {
        Self { layout, noise }
    }

    /// The detector's random stream.
    pub fn detector_rng(self) -> ChaCha8Rng {
        let l = self.layout;
        ChaCha8Rng::from_seed(key([DOMAIN_DETECTOR, l.set(), l.index(), self.noise]))
    }
}

fn key(words: [u64; 4]) -> [u8; 32] {
    let mut key = [0; 32];
    for (chunk, word) in key.chunks_exact_mut(8).zip(words) {
        chunk.copy_from_slice(&word.to_le_bytes());
    }
    key
}

/// A uniform draw in `[0, 1)` with 53 random bits.
pub(crate) fn unit(rng: &mut impl Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A uniform integer in `0..n` (`n > 0`), by rejection, so exactly uniform.
pub(crate) fn below(rng: &mut impl Rng, n: usize) -> usize {
    let n = n.max(1) as u64;
    // The largest multiple of n that fits; draws at or above it are rejected.
    let zone = u64::MAX - (u64::MAX % n + 1) % n;
    loop {
        let x = rng.next_u64();
        if x <= zone {
            return (x % n) as usize;
        }
    }
}

/// A uniform integer in `lo..=hi` (`lo <= hi`).
pub(crate) fn between(rng: &mut impl Rng, lo: u32, hi: u32) -> u32 {
    lo + below(rng, (hi - lo) as usize + 1) as u32
}

#[cfg(test)]
mod tests {
    use std::collections::HashSet;

    use super::*;

    #[test]
    fn train_test_and_validation_streams_are_disjoint() {
        let mut keys = HashSet::new();
        for k in (0..2_000).chain([u64::MAX - 1, u64::MAX]) {
            assert!(keys.insert(LayoutSeed::Train(k).key()));
            assert!(keys.insert(LayoutSeed::Test(k).key()));
            assert!(keys.insert(LayoutSeed::Validation(k).key()));
        }
        assert_ne!(LayoutSeed::Train(0).key(), LayoutSeed::Test(0).key());
        // The streams themselves differ from the first draw.
        let a = LayoutSeed::Train(5).layout_rng().next_u64();
        let b = LayoutSeed::Test(5).layout_rng().next_u64();
        assert_ne!(a, b);
        // The detector stream is not a layout stream.
        let d = EpisodeSeed::new(LayoutSeed::Train(5), 0)
            .detector_rng()
            .next_u64();
        assert_ne!(a, d);
    }

    #[test]
    fn seeds_print_and_parse() {
        for seed in [
            LayoutSeed::Train(3),
            LayoutSeed::Test(u64::MAX),
            LayoutSeed::Validation(7),
        ] {
            assert_eq!(seed.to_string().parse::<LayoutSeed>(), Ok(seed));
        }
        assert!("val:3".parse::<LayoutSeed>().is_err());
        assert!("train:-1".parse::<LayoutSeed>().is_err());
        assert!("train".parse::<LayoutSeed>().is_err());
    }

    #[test]
    fn draws_are_in_range_and_reproducible() {
        let mut rng = LayoutSeed::Train(1).layout_rng();
        let xs: Vec<usize> = (0..1000).map(|_| below(&mut rng, 7)).collect();
        assert!(xs.iter().all(|&x| x < 7));
        assert!((0..7).all(|v| xs.contains(&v)));
        let mut again = LayoutSeed::Train(1).layout_rng();
        let ys: Vec<usize> = (0..1000).map(|_| below(&mut again, 7)).collect();
        assert_eq!(xs, ys);
        let u = unit(&mut rng);
        assert!((0.0..1.0).contains(&u));
        assert!((0..100).all(|_| (2..=3).contains(&between(&mut rng, 2, 3))));
        assert_eq!(below(&mut rng, 1), 0);
    }
}
