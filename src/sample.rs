//! Seeded random valid HMAAC messages.

use msg::HmaacMessage;
use proptest::strategy::{Strategy, ValueTree};
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

/// `count` random valid messages; the same seed always gives the same messages.
pub fn messages(seed: u64, count: usize) -> Vec<HmaacMessage> {
    let mut seed_bytes = [0u8; 32];
    seed_bytes[..8].copy_from_slice(&seed.to_le_bytes());
    let rng = TestRng::from_seed(RngAlgorithm::ChaCha, &seed_bytes);
    let mut runner = TestRunner::new_with_rng(Config::default(), rng);
    let strategy = msg::strategies::hmaac_message();
    (0..count)
        .filter_map(|_| {
            strategy
                .new_tree(&mut runner)
                .ok()
                .map(|tree| tree.current())
        })
        .collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn same_seed_same_messages() {
        assert_eq!(super::messages(7, 20), super::messages(7, 20));
        assert_ne!(super::messages(7, 20), super::messages(8, 20));
        assert_eq!(super::messages(7, 20).len(), 20);
    }
}
