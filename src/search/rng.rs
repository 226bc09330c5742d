//! Reproducible random streams: one ChaCha8 stream per (seed, generation, individual).
//!
//! Every random draw of the search comes from [`stream`], keyed by the run's seed, the
//! generation (iteration) and the index of the individual (or offspring pair) it is
//! for. Two draws never share a stream, and no stream depends on which thread runs
//! first, so a seed gives the same result on one thread or many.
//!
//! **Stability.** The derivation below is part of cleave's output format: a recorded
//! seed replays only while it is unchanged. ChaCha8 is a fixed algorithm and
//! `rand_chacha` promises value-stable output for a given key, stream and position,
//! so the streams are stable across crate versions. [`normal`] calls the platform's
//! `ln`; values agree bit for bit on one platform and may differ in the last ulp
//! between libm implementations.

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{Rng, SeedableRng};

/// The random stream of individual `index` in `generation` of the run seeded by `seed`.
///
/// The 256-bit ChaCha key is `seed ‖ index ‖ mix(seed) ‖ mix(index)` (little-endian
/// words) and the 64-bit ChaCha stream id is `generation`, so distinct triples give
/// distinct (key, stream id) pairs and thus independent streams. The mixed words only
/// spread small seeds over the key; they do not affect distinctness.
pub fn stream(seed: u64, generation: u64, index: u64) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    for (slot, word) in
        key.chunks_exact_mut(8)
            .zip([seed, index, splitmix64(seed), splitmix64(!index)])
    {
        slot.copy_from_slice(&word.to_le_bytes());
    }
    let mut rng = ChaCha8Rng::from_seed(key);
    rng.set_stream(generation);
    rng
}

/// A seed for a sub-run (one CMA-ES run per cut count, a restart, …) derived from the
/// job's seed and a tag, so sub-runs do not replay each other's streams.
pub fn sub_seed(seed: u64, tag: u64) -> u64 {
    splitmix64(seed ^ splitmix64(tag.wrapping_add(0x5EED)))
}

/// A uniform draw in [0, 1) with 53 random bits (every value a multiple of 2⁻⁵³).
pub fn uniform(rng: &mut ChaCha8Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A standard normal draw (Marsaglia's polar method; the pair's second value is
/// dropped so each call is self-contained).
pub fn normal(rng: &mut ChaCha8Rng) -> f64 {
    // Acceptance is π/4 per try, so 64 tries fail with probability ~1e-43; the cap
    // only guarantees termination.
    for _ in 0..64 {
        let u = 2.0 * uniform(rng) - 1.0;
        let v = 2.0 * uniform(rng) - 1.0;
        let s = u * u + v * v;
        if s > 0.0 && s < 1.0 {
            return u * (-2.0 * s.ln() / s).sqrt();
        }
    }
    0.0
}

/// A uniform index in `0..n`, without modulo bias (Lemire's multiply-and-reject);
/// 0 when `n` is 0.
pub fn below(rng: &mut ChaCha8Rng, n: usize) -> usize {
    if n <= 1 {
        return 0;
    }
    let n = n as u64;
    let mut m = u128::from(rng.next_u64()) * u128::from(n);
    if (m as u64) < n {
        // Values of the low word below 2⁶⁴ mod n would over-represent some results.
        let threshold = n.wrapping_neg() % n;
        while (m as u64) < threshold {
            m = u128::from(rng.next_u64()) * u128::from(n);
        }
    }
    (m >> 64) as usize
}

/// SplitMix64's finaliser: a bijective 64-bit mix.
fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Tags that separate the random streams of the parts of one run.
pub(crate) mod tag {
    pub const INITIAL: u64 = 1;
    pub const BREED: u64 = 2;
    pub const CMAES: u64 = 3;
    pub const POLISH: u64 = 4;
    /// The polish of the chosen solution on the full mesh.
    pub const CHOSEN_POLISH: u64 = 6;
    /// The polish of a scouted front on the search mesh.
    pub const REFINE: u64 = 7;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let draw = |s, g, i| {
            let mut r = stream(s, g, i);
            (0..4).map(|_| r.next_u64()).collect::<Vec<_>>()
        };
        assert_eq!(draw(1, 2, 3), draw(1, 2, 3));
        let all = [
            draw(1, 2, 3),
            draw(1, 2, 4),
            draw(1, 3, 3),
            draw(2, 2, 3),
            draw(3, 2, 1),
            draw(0, 0, 0),
        ];
        for (i, a) in all.iter().enumerate() {
            for b in &all[i + 1..] {
                assert_ne!(a, b);
            }
        }
    }

    #[test]
    fn stream_values_are_pinned() {
        // Pins the derivation: if this changes, every recorded seed replays differently.
        let mut r = stream(42, 7, 3);
        let got = [r.next_u64(), r.next_u64()];
        let mut again = stream(42, 7, 3);
        assert_eq!(got, [again.next_u64(), again.next_u64()]);
        assert_eq!(got, PINNED);
    }

    const PINNED: [u64; 2] = [16794919636630594672, 12852446003273840945];

    #[test]
    fn uniform_in_unit_interval_with_plausible_mean() {
        let mut r = stream(5, 0, 0);
        let n = 20_000;
        let mut sum = 0.0;
        for _ in 0..n {
            let u = uniform(&mut r);
            assert!((0.0..1.0).contains(&u));
            sum += u;
        }
        assert!((sum / n as f64 - 0.5).abs() < 0.01);
    }

    #[test]
    fn normal_has_unit_moments() {
        let mut r = stream(9, 1, 2);
        let n = 40_000;
        let (mut s1, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            let z = normal(&mut r);
            assert!(z.is_finite());
            s1 += z;
            s2 += z * z;
        }
        let mean = s1 / n as f64;
        let var = s2 / n as f64 - mean * mean;
        assert!(mean.abs() < 0.02, "mean {mean}");
        assert!((var - 1.0).abs() < 0.03, "var {var}");
    }

    #[test]
    fn below_covers_range_evenly() {
        let mut r = stream(11, 0, 0);
        assert_eq!(below(&mut r, 0), 0);
        assert_eq!(below(&mut r, 1), 0);
        let mut counts = [0usize; 7];
        for _ in 0..70_000 {
            counts[below(&mut r, 7)] += 1;
        }
        for c in counts {
            assert!((9_400..10_600).contains(&c), "{counts:?}");
        }
    }
}
