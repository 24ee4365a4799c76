//! Random draws built from `next_u64` of a caller-supplied, seeded RNG.
//!
//! Every function takes `&mut R` with `R: rand::Rng` (rand 0.10's core trait), so each run is
//! reproducible from the seed its caller records; nothing here owns an RNG or reads entropy.
//! The draws are written out (as in `msg::link`) instead of using `rand`'s distributions so the
//! exact number of `next_u64` calls per sample is fixed and documented:
//!
//! | function | `next_u64` calls | result |
//! |---|---|---|
//! | [`unit()`] | 1 | uniform in `[0, 1)`, 53 random bits |
//! | [`uniform`] | 1 | uniform in `[lo, hi)` as `f32` |
//! | [`standard_normal`] | 2 | N(0, 1) by Box-Muller (the sine half is discarded) |
//! | [`index`] | 1 | uniform in `0..n` (multiply-shift; bias below `n / 2^64`) |
//! | [`gumbel`] | 1 | standard Gumbel `-ln(-ln u)` |

use rand::Rng;

/// A uniform in `[0, 1)` from the top 53 bits of one `next_u64`.
pub fn unit<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A uniform in `[lo, hi)`, computed in `f64` and rounded to `f32`.
pub fn uniform<R: Rng + ?Sized>(rng: &mut R, lo: f32, hi: f32) -> f32 {
    let (lo, hi) = (f64::from(lo), f64::from(hi));
    (lo + (hi - lo) * unit(rng)) as f32
}

/// A standard normal draw (Box-Muller, cosine branch; two `next_u64` per draw).
pub fn standard_normal<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    // 1 - unit is in (0, 1], so the logarithm is finite.
    let u1 = 1.0 - unit(rng);
    let u2 = unit(rng);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A uniform index in `0..n` (Lemire's multiply-shift without rejection; `n` must be > 0).
pub fn index<R: Rng + ?Sized>(rng: &mut R, n: usize) -> usize {
    ((u128::from(rng.next_u64()) * n as u128) >> 64) as usize
}

/// A standard Gumbel draw `-ln(-ln u)` with `u` in `(0, 1)`.
pub fn gumbel<R: Rng + ?Sized>(rng: &mut R) -> f32 {
    // Centre of the 2^-53 grid cell: never 0 or 1, so both logarithms are finite.
    let u = ((rng.next_u64() >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64);
    (-(-u.ln()).ln()) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn draws_are_seeded_and_in_range() {
        let mut a = ChaCha8Rng::seed_from_u64(3);
        let mut b = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..1000 {
            let u = unit(&mut a);
            assert_eq!(u.to_bits(), unit(&mut b).to_bits());
            assert!((0.0..1.0).contains(&u));
            let x = uniform(&mut a, -2.0, 3.0);
            assert_eq!(x.to_bits(), uniform(&mut b, -2.0, 3.0).to_bits());
            assert!((-2.0..=3.0).contains(&x));
            let i = index(&mut a, 7);
            assert_eq!(i, index(&mut b, 7));
            assert!(i < 7);
            assert!(gumbel(&mut a).is_finite());
            assert!(gumbel(&mut b).is_finite());
        }
    }

    #[test]
    fn normal_has_unit_moments() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let n = 200_000;
        let (mut s, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            let z = standard_normal(&mut rng);
            s += z;
            s2 += z * z;
        }
        let mean = s / n as f64;
        let var = s2 / n as f64 - mean * mean;
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((var - 1.0).abs() < 0.02, "{var}");
    }
}
