//! Target networks: the soft (Polyak) update `theta' <- tau theta + (1 - tau) theta'`.

use crate::network::Network;

/// Moves `target` towards `online` by `tau` (1 copies, 0 leaves `target` unchanged).
///
/// # Panics
/// If the two networks have different layouts.
pub fn soft_update<N: Network + ?Sized>(target: &mut N, online: &N, tau: f32) {
    assert_eq!(
        target.layout(),
        online.layout(),
        "soft update between different networks"
    );
    let keep = 1.0 - tau;
    for (t, &o) in target.params_mut().iter_mut().zip(online.params()) {
        *t = tau * o + keep * *t;
    }
}

/// Copies `online` into `target` (a hard update, e.g. at initialisation).
///
/// # Panics
/// If the two networks have different layouts.
pub fn hard_update<N: Network + ?Sized>(target: &mut N, online: &N) {
    assert_eq!(
        target.layout(),
        online.layout(),
        "hard update between different networks"
    );
    target.params_mut().copy_from_slice(online.params());
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::activation::Activation;
    use crate::dense::Init;
    use crate::mlp::Mlp;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn soft_update_is_the_polyak_average() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let online = Mlp::new(&[2, 3, 1], Activation::Identity, Init::Torch, &mut rng);
        let mut target = Mlp::new(&[2, 3, 1], Activation::Identity, Init::Torch, &mut rng);
        let before = target.params().to_vec();
        soft_update(&mut target, &online, 0.01);
        for ((t, b), o) in target.params().iter().zip(&before).zip(online.params()) {
            assert_eq!(*t, 0.01 * o + 0.99 * b);
        }
        soft_update(&mut target, &online, 1.0);
        assert_eq!(target.params(), online.params());
        hard_update(&mut target, &online);
        assert_eq!(target, online);
    }
}
