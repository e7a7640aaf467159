//! Named random streams: every component draws from its own generator, derived from the
//! scenario seed and the component's name only. So the plant noise drawn inside `sim` and
//! inside the separate `plant` process are the same numbers, whatever else runs.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Stream of the plant's process noise ε_k.
pub const PLANT_NOISE: &str = "plant.noise";
/// Stream of the adaptive controller's initial weights ẑ_0.
pub const INITIAL_WEIGHTS: &str = "controller.initial_weights";

/// The generator of stream `name` under scenario seed `seed`.
pub fn stream(seed: u64, name: &str) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(splitmix64(seed ^ fnv1a64(name.as_bytes())))
}

/// FNV-1a, 64 bit: a stable hash of the stream name (std's hashers are not stable across releases).
fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |hash, &b| {
        (hash ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// SplitMix64 finaliser: spreads nearby seeds over the whole 64-bit space.
fn splitmix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn same_seed_and_name_give_the_same_numbers() {
        let a: Vec<u64> = (0..4)
            .map({
                let mut r = stream(7, PLANT_NOISE);
                move |_| r.next_u64()
            })
            .collect();
        let b: Vec<u64> = (0..4)
            .map({
                let mut r = stream(7, PLANT_NOISE);
                move |_| r.next_u64()
            })
            .collect();
        assert_eq!(a, b);
    }

    #[test]
    fn names_and_seeds_separate_the_streams() {
        let first = |seed, name| stream(seed, name).next_u64();
        assert_ne!(first(7, PLANT_NOISE), first(7, INITIAL_WEIGHTS));
        assert_ne!(first(7, PLANT_NOISE), first(8, PLANT_NOISE));
    }

    #[test]
    fn fnv1a_matches_the_published_test_vector() {
        // FNV-1a 64 of "a" from the reference test suite.
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
    }
}
