//! Counter-based random numbers: Philox4x32-10 (Salmon et al., "Parallel
//! random numbers: as easy as 1, 2, 3", SC 2011).
//!
//! Every variate is a pure function of `(seed, stream, step, cell)`, so a run
//! is reproducible from its seed, identical for any number of threads, and
//! resumable without storing generator state.

const M0: u64 = 0xD251_1F53;
const M1: u64 = 0xCD9E_8D57;
const W0: u32 = 0x9E37_79B9;
const W1: u32 = 0xBB67_AE85;

/// Independent families of variates drawn from the same seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Stream {
    /// Translational noise of the Brownian step.
    Translation = 1,
    /// Rotational noise of active polarities.
    Rotation = 2,
    /// Initial polarity angles.
    InitialAngle = 3,
    /// Initial positions.
    InitialPosition = 4,
}

/// The 128 random bits for one `(seed, stream, step, cell)`.
#[inline]
pub fn philox(seed: u64, stream: Stream, step: u64, cell: u32) -> [u32; 4] {
    philox4x32_10(
        [cell, step as u32, (step >> 32) as u32, stream as u32],
        [seed as u32, (seed >> 32) as u32],
    )
}

/// Ten Philox rounds on counter `c` with key `k`.
#[inline]
fn philox4x32_10(mut c: [u32; 4], mut k: [u32; 2]) -> [u32; 4] {
    for _ in 0..10 {
        let p0 = M0 * c[0] as u64;
        let p1 = M1 * c[2] as u64;
        c = [
            (p1 >> 32) as u32 ^ c[1] ^ k[0],
            p1 as u32,
            (p0 >> 32) as u32 ^ c[3] ^ k[1],
            p0 as u32,
        ];
        k = [k[0].wrapping_add(W0), k[1].wrapping_add(W1)];
    }
    c
}

/// A uniform variate in `(0, 1]` from 53 random bits.
#[inline]
fn open_unit(hi: u32, lo: u32) -> f64 {
    let bits = ((hi as u64) << 21) ^ (lo as u64 >> 11);
    ((bits & ((1 << 53) - 1)) + 1) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Two independent standard normal variates (Box-Muller) for one key.
#[inline]
pub fn normal_pair(seed: u64, stream: Stream, step: u64, cell: u32) -> [f64; 2] {
    let r = philox(seed, stream, step, cell);
    let u1 = open_unit(r[0], r[1]);
    let u2 = open_unit(r[2], r[3]);
    let radius = (-2.0 * u1.ln()).sqrt();
    let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
    [radius * c, radius * s]
}

/// Two independent uniform variates in `(0, 1]` for one key.
#[inline]
pub fn uniform_pair(seed: u64, stream: Stream, step: u64, cell: u32) -> [f64; 2] {
    let r = philox(seed, stream, step, cell);
    [open_unit(r[0], r[1]), open_unit(r[2], r[3])]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn philox_known_answer() {
        // Random123's published known-answer test for philox4x32-10 with
        // counter = key = 0: 6627e8d5 e169c58d bc57ac4c 9b00dbd8.
        assert_eq!(
            philox4x32_10([0; 4], [0; 2]),
            [0x6627_e8d5, 0xe169_c58d, 0xbc57_ac4c, 0x9b00_dbd8]
        );
    }

    #[test]
    fn normals_have_unit_variance_and_no_correlation() {
        let n = 200_000;
        let (mut s1, mut s2, mut s11, mut s22, mut s12) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for i in 0..n {
            let [a, b] = normal_pair(42, Stream::Translation, i as u64 / 7, (i % 7) as u32);
            s1 += a;
            s2 += b;
            s11 += a * a;
            s22 += b * b;
            s12 += a * b;
        }
        let nf = n as f64;
        let tol = 5.0 / nf.sqrt();
        assert!((s1 / nf).abs() < tol && (s2 / nf).abs() < tol);
        assert!((s11 / nf - 1.0).abs() < 3.0 * tol && (s22 / nf - 1.0).abs() < 3.0 * tol);
        assert!((s12 / nf).abs() < tol);
    }

    #[test]
    fn keys_give_distinct_streams() {
        let a = normal_pair(1, Stream::Translation, 5, 3);
        assert_ne!(a, normal_pair(2, Stream::Translation, 5, 3));
        assert_ne!(a, normal_pair(1, Stream::Rotation, 5, 3));
        assert_ne!(a, normal_pair(1, Stream::Translation, 6, 3));
        assert_ne!(a, normal_pair(1, Stream::Translation, 5, 4));
        assert_eq!(a, normal_pair(1, Stream::Translation, 5, 3));
    }
}
