//! Counter-based random numbers: Philox4x32-10 (Salmon et al., "Parallel
//! random numbers: as easy as 1, 2, 3", SC 2011).
//!
//! Every variate is a pure function of `(seed, stream, step, cell)`, so a run
//! is reproducible from its seed, identical for any number of threads, and
//! resumable without storing generator state. The ziggurat's tables, tail
//! and wedges use the `libm` crate's `exp` and `log`, written in plain
//! IEEE-754 arithmetic, not the host C library: glibc picks FMA or SSE2
//! versions by CPU, and they differ in the last bit for about 1 input in
//! 1,400 (measured here for `exp`; 1 in 10,000 for `log`), so the same seed
//! would not give the same normals on every machine.

/// The name of the noise stream this version draws: counter-based Philox
/// blocks turned into normals by the ziggurat, with portable `exp` and `log`
/// (and portable `sin`/`cos` for active polarities). A checkpoint records
/// it, so that a run is never resumed with other noise than it began with.
pub const NOISE_STREAM: &str = "philox4x32-10 ziggurat-128 portable-libm";

/// The stream of vmsoft before 2026-12-13 (Box-Muller on the same blocks),
/// as recorded for checkpoints that carry no stream name.
pub const LEGACY_NOISE_STREAM: &str = "philox4x32-10 box-muller";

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

/// Layers of the ziggurat.
const LAYERS: usize = 128;
/// Start of the tail, `r`, and the area `v` of each layer, for 128 layers
/// (Marsaglia and Tsang, "The ziggurat method for generating random
/// variables", J. Stat. Softw. 5, 2000).
const TAIL_START: f64 = 3.442_619_855_899;
const LAYER_AREA: f64 = 9.912_563_035_262_17e-3;

/// Layer edges `x_i` (with `x_0 = v / f(r)` the base's pseudo-width and
/// `x_128 = 0`) and the rectangle acceptance ratios `x_{i+1} / x_i`, for
/// `f(x) = exp(-x^2 / 2)` (Doornik's ZIGNOR layout, 2005).
struct Ziggurat {
    edge: [f64; LAYERS + 1],
    ratio: [f64; LAYERS],
    /// `(ratio[i], edge[i])` side by side, so that the four-lane first
    /// comparison reads both of a lane's values with one 16-byte load.
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    ratio_and_edge: [[f64; 2]; LAYERS],
}

fn ziggurat() -> &'static Ziggurat {
    static TABLES: std::sync::OnceLock<Ziggurat> = std::sync::OnceLock::new();
    TABLES.get_or_init(|| {
        let mut edge = [0.0; LAYERS + 1];
        let mut f = libm::exp(-0.5 * TAIL_START * TAIL_START);
        edge[0] = LAYER_AREA / f;
        edge[1] = TAIL_START;
        for i in 2..LAYERS {
            edge[i] = (-2.0 * libm::log(LAYER_AREA / edge[i - 1] + f)).sqrt();
            f = libm::exp(-0.5 * edge[i] * edge[i]);
        }
        let mut ratio = [0.0; LAYERS];
        for i in 0..LAYERS {
            ratio[i] = edge[i + 1] / edge[i];
        }
        let ratio_and_edge = std::array::from_fn(|i| [ratio[i], edge[i]]);
        Ziggurat {
            edge,
            ratio,
            ratio_and_edge,
        }
    })
}

/// A uniform variate in `(-1, 1)` from the top 53 of 64 bits.
#[inline]
fn symmetric_unit(bits: u64) -> f64 {
    ((bits >> 11) as f64 + 0.5) * (1.0 / (1u64 << 52) as f64) - 1.0
}

/// One standard normal variate by the ziggurat from 64 random bits (7 pick
/// the layer, 53 the abscissa). About 99% of draws end in the first
/// comparison; the rest take more bits from `more`.
#[inline]
fn ziggurat_normal(bits: u64, more: &mut impl FnMut() -> u64) -> f64 {
    let z = ziggurat();
    let layer = (bits & (LAYERS as u64 - 1)) as usize;
    let u = symmetric_unit(bits);
    if u.abs() < z.ratio[layer] {
        return u * z.edge[layer];
    }
    ziggurat_slow(z, layer, u, more)
}

/// The base layer's tail and the wedges of the ziggurat, with redraws.
#[cold]
fn ziggurat_slow(
    z: &Ziggurat,
    mut layer: usize,
    mut u: f64,
    more: &mut impl FnMut() -> u64,
) -> f64 {
    let unit = |bits: u64| ((bits >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64);
    loop {
        if layer == 0 {
            // Marsaglia's tail method beyond r.
            loop {
                let x = libm::log(unit(more())) / TAIL_START;
                let y = libm::log(unit(more()));
                if -2.0 * y >= x * x {
                    return if u < 0.0 {
                        x - TAIL_START
                    } else {
                        TAIL_START - x
                    };
                }
            }
        }
        let x = u * z.edge[layer];
        let f0 = libm::exp(-0.5 * (z.edge[layer] * z.edge[layer] - x * x));
        let f1 = libm::exp(-0.5 * (z.edge[layer + 1] * z.edge[layer + 1] - x * x));
        if f1 + unit(more()) * (f0 - f1) < 1.0 {
            return x;
        }
        let bits = more();
        layer = (bits & (LAYERS as u64 - 1)) as usize;
        u = symmetric_unit(bits);
        if u.abs() < z.ratio[layer] {
            return u * z.edge[layer];
        }
    }
}

/// Two independent standard normal variates for one key, by the ziggurat:
/// one Philox block gives both in about 98% of calls; the rare redraws read
/// further blocks at counters no other key uses.
#[inline]
pub fn normal_pair(seed: u64, stream: Stream, step: u64, cell: u32) -> [f64; 2] {
    normals_of_block(philox(seed, stream, step, cell), seed, stream, step, cell)
}

/// [`normal_pair`] for four cells at once, `cells[j]` in entry `j`, bit
/// for bit; with `wide` (from [`vmsoft_geometry::wide_lanes`]) the four
/// Philox blocks are computed together in AVX2 (integer arithmetic: exact).
#[inline]
pub fn normal_pairs(
    seed: u64,
    stream: Stream,
    step: u64,
    cells: [u32; 4],
    wide: bool,
) -> [[f64; 2]; 4] {
    #[cfg(target_arch = "x86_64")]
    if wide {
        // SAFETY: `wide` comes from `wide_lanes`, which checked for AVX2.
        return unsafe { normal_pairs_avx2(seed, stream, step, [cells]) }[0];
    }
    let blocks = philox_four(seed, stream, step, cells, wide);
    let mut normals = [[0.0; 2]; 4];
    for j in 0..4 {
        normals[j] = normals_of_block(blocks[j], seed, stream, step, cells[j]);
    }
    normals
}

/// [`normal_pairs`] for eight cells, `cells[j]` in entry `j`, bit for bit;
/// with `wide`, the two groups of four share one pass of Philox rounds.
#[inline]
pub fn normal_pairs8(
    seed: u64,
    stream: Stream,
    step: u64,
    cells: [u32; 8],
    wide: bool,
) -> [[f64; 2]; 8] {
    let halves = [
        [cells[0], cells[1], cells[2], cells[3]],
        [cells[4], cells[5], cells[6], cells[7]],
    ];
    #[cfg(target_arch = "x86_64")]
    // SAFETY: `wide` comes from `wide_lanes`, which checked for AVX2.
    let [a, b] = if wide {
        unsafe { normal_pairs_avx2(seed, stream, step, halves) }
    } else {
        halves.map(|cells| normal_pairs(seed, stream, step, cells, wide))
    };
    #[cfg(not(target_arch = "x86_64"))]
    let [a, b] = halves.map(|cells| normal_pairs(seed, stream, step, cells, wide));
    std::array::from_fn(|j| if j < 4 { a[j] } else { b[j - 4] })
}

/// [`normal_pairs`] in AVX2: the Philox blocks, their 64-bit words and the
/// ziggurat's first comparison four lanes at a time, with the same integer
/// and IEEE-754 operations as [`ziggurat_normal`], so the same bits. A cell
/// with a draw that the first comparison rejects (about 2% of cells) is
/// redone from its block by [`normals_of_block`].
///
/// The lanes hold the cells in the order `0, 2, 1, 3` ([`LANE_OF_ENTRY`]),
/// so that the two unpacks that pair each cell's `x` with its `y` put
/// cells 0, 1 and cells 2, 3 side by side, ready to store, with no shuffle
/// across the register's halves.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn normal_pairs_avx2<const R: usize>(
    seed: u64,
    stream: Stream,
    step: u64,
    cells: [[u32; 4]; R],
) -> [[[f64; 2]; 4]; R] {
    use std::arch::x86_64::*;
    let lanes = cells.map(|[a, b, c, d]| [a, c, b, d]);
    let words = philox_lanes_avx2(seed, stream, step, lanes);
    let z = ziggurat();
    let low = _mm256_set1_epi64x(0xffff_ffff);
    let mut normals = [[[0.0; 2]; 4]; R];
    for r in 0..R {
        // The low halves of the lanes hold the block's words (see
        // `philox_lanes_avx2`): words 0 and 1 make the first draw's 64 bits,
        // words 2 and 3 the second's.
        let [c0, c1, c2, c3] = words[r];
        let first = _mm256_or_si256(_mm256_slli_epi64::<32>(c0), _mm256_and_si256(c1, low));
        let second = _mm256_or_si256(_mm256_slli_epi64::<32>(c2), _mm256_and_si256(c3, low));
        let (x, x_accepted) = ziggurat_first_try_avx2(z, first);
        let (y, y_accepted) = ziggurat_first_try_avx2(z, second);
        // Per 128-bit half, the first unpack takes the half's first lane
        // (cells 0 and 1), the second its second lane (cells 2 and 3).
        let out = normals[r].as_mut_ptr().cast::<f64>();
        // SAFETY: `normals[r]` is eight contiguous f64.
        unsafe {
            _mm256_storeu_pd(out, _mm256_unpacklo_pd(x, y));
            _mm256_storeu_pd(out.add(4), _mm256_unpackhi_pd(x, y));
        }
        let mut redo = !(x_accepted & y_accepted) & 0b1111;
        if redo != 0 {
            let blocks = lanes_to_blocks(words[r]);
            while redo != 0 {
                let lane = redo.trailing_zeros() as usize;
                redo &= redo - 1;
                let j = LANE_OF_ENTRY[lane];
                normals[r][j] = normals_of_block(blocks[lane], seed, stream, step, cells[r][j]);
            }
        }
    }
    normals
}

/// The cell entry each AVX2 lane of [`normal_pairs_avx2`] holds (the map is
/// its own inverse; the lanes are filled by a literal swap of entries 1
/// and 2).
#[cfg(target_arch = "x86_64")]
const LANE_OF_ENTRY: [usize; 4] = [0, 2, 1, 3];

/// The first comparison of [`ziggurat_normal`] on four draws of 64 bits:
/// the variates `u * x_layer` and a mask of the lanes where `|u|` fell
/// below the layer's ratio (the others need [`ziggurat_slow`]). Each lane's
/// ratio and edge are read as one pair, with one 16-byte load.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx2")]
fn ziggurat_first_try_avx2(
    z: &Ziggurat,
    bits: std::arch::x86_64::__m256i,
) -> (std::arch::x86_64::__m256d, i32) {
    use std::arch::x86_64::*;
    // (bits >> 11) as f64, exactly: its high 21 and low 32 bits are placed
    // in the mantissas of 2^84 and 2^52, which are then taken away (exact),
    // and the two summed (exact, as the sum is below 2^53).
    let top = _mm256_srli_epi64::<11>(bits);
    let high = _mm256_or_si256(
        _mm256_srli_epi64::<32>(top),
        _mm256_set1_epi64x(0x4530_0000_0000_0000),
    );
    let low = _mm256_or_si256(
        _mm256_and_si256(top, _mm256_set1_epi64x(0xffff_ffff)),
        _mm256_set1_epi64x(0x4330_0000_0000_0000),
    );
    let (two_84, two_52) = (
        f64::from_bits(0x4530_0000_0000_0000),
        f64::from_bits(0x4330_0000_0000_0000),
    );
    let high = _mm256_sub_pd(_mm256_castsi256_pd(high), _mm256_set1_pd(two_84));
    let low = _mm256_sub_pd(_mm256_castsi256_pd(low), _mm256_set1_pd(two_52));
    let whole = _mm256_add_pd(high, low);
    // As `symmetric_unit`.
    let u = _mm256_sub_pd(
        _mm256_mul_pd(
            _mm256_add_pd(whole, _mm256_set1_pd(0.5)),
            _mm256_set1_pd(1.0 / (1u64 << 52) as f64),
        ),
        _mm256_set1_pd(1.0),
    );
    // Four loads rather than gathers, which are slow on AMD CPUs.
    let mut layers = [0u64; 4];
    // SAFETY: four u64.
    unsafe { _mm256_storeu_si256(layers.as_mut_ptr().cast(), bits) };
    let pair = |lane: usize| {
        let [ratio, edge] = z.ratio_and_edge[layers[lane] as usize & (LAYERS - 1)];
        _mm_set_pd(edge, ratio)
    };
    // Lanes 0 and 2 in one register, 1 and 3 in the other: unpacking per
    // 128-bit half then gives the ratios [r0, r1, r2, r3] and the edges in
    // lane order.
    let pairs_02 = _mm256_set_m128d(pair(2), pair(0));
    let pairs_13 = _mm256_set_m128d(pair(3), pair(1));
    let ratio = _mm256_unpacklo_pd(pairs_02, pairs_13);
    let edge = _mm256_unpackhi_pd(pairs_02, pairs_13);
    let magnitude = _mm256_andnot_pd(_mm256_set1_pd(-0.0), u);
    let accepted = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(magnitude, ratio));
    (_mm256_mul_pd(u, edge), accepted)
}

/// [`philox`] for four cells: entry `j` is the block of `cells[j]`.
#[inline]
pub fn philox_four(
    seed: u64,
    stream: Stream,
    step: u64,
    cells: [u32; 4],
    wide: bool,
) -> [[u32; 4]; 4] {
    #[cfg(target_arch = "x86_64")]
    if wide {
        // SAFETY: `wide` comes from `wide_lanes`, which checked for AVX2.
        return unsafe { philox_four_avx2(seed, stream, step, cells) };
    }
    let _ = wide;
    cells.map(|cell| philox(seed, stream, step, cell))
}

/// [`philox4x32_10`] on four counters that differ only in their first word,
/// one per 64-bit lane (the 32 x 32 -> 64 bit products are `vpmuludq`'s).
/// The high halves of the lanes carry junk that no later step reads: the
/// multiplications read only the low halves, and so does the result.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn philox_four_avx2(seed: u64, stream: Stream, step: u64, cells: [u32; 4]) -> [[u32; 4]; 4] {
    let [words] = philox_lanes_avx2(seed, stream, step, [cells]);
    lanes_to_blocks(words)
}

/// The four output words of [`philox_four_avx2`]'s blocks as registers:
/// register `w` holds word `w` of block `j` in the low half of lane `j`.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx2")]
fn philox_lanes_avx2<const R: usize>(
    seed: u64,
    stream: Stream,
    step: u64,
    cells: [[u32; 4]; R],
) -> [[std::arch::x86_64::__m256i; 4]; R] {
    use std::arch::x86_64::*;
    let word = |w: u32| _mm256_set1_epi64x(i64::from(w));
    // R groups of four counters, their rounds interleaved: each round waits
    // on the last one's products, so one group alone leaves the multiplier
    // idle most of the time.
    let mut c = cells.map(|cells| {
        [
            _mm256_setr_epi64x(
                i64::from(cells[0]),
                i64::from(cells[1]),
                i64::from(cells[2]),
                i64::from(cells[3]),
            ),
            word(step as u32),
            word((step >> 32) as u32),
            word(stream as u32),
        ]
    });
    let (m0, m1) = (word(M0 as u32), word(M1 as u32));
    let mut k = [seed as u32, (seed >> 32) as u32];
    for _ in 0..10 {
        let (k0, k1) = (word(k[0]), word(k[1]));
        for [c0, c1, c2, c3] in &mut c {
            let p0 = _mm256_mul_epu32(m0, *c0);
            let p1 = _mm256_mul_epu32(m1, *c2);
            *c0 = _mm256_xor_si256(_mm256_xor_si256(_mm256_srli_epi64::<32>(p1), *c1), k0);
            *c1 = p1;
            *c2 = _mm256_xor_si256(_mm256_xor_si256(_mm256_srli_epi64::<32>(p0), *c3), k1);
            *c3 = p0;
        }
        k = [k[0].wrapping_add(W0), k[1].wrapping_add(W1)];
    }
    c
}

/// Blocks `j = 0..4` from the word registers of [`philox_lanes_avx2`].
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx2")]
fn lanes_to_blocks(words: [std::arch::x86_64::__m256i; 4]) -> [[u32; 4]; 4] {
    use std::arch::x86_64::*;
    let mut lanes = [[0u64; 4]; 4];
    for (lane, c) in lanes.iter_mut().zip(words) {
        // SAFETY: four u64, in bounds.
        unsafe { _mm256_storeu_si256(lane.as_mut_ptr().cast(), c) };
    }
    let mut blocks = [[0u32; 4]; 4];
    for (j, block) in blocks.iter_mut().enumerate() {
        *block = [0, 1, 2, 3].map(|w| lanes[w][j] as u32);
    }
    blocks
}

/// The two normals of one Philox block `r` of key `(seed, stream, step,
/// cell)`, whose redraws (rare) read further blocks of the same key.
#[inline]
fn normals_of_block(r: [u32; 4], seed: u64, stream: Stream, step: u64, cell: u32) -> [f64; 2] {
    let (first, second) = (
        ((r[0] as u64) << 32) | r[1] as u64,
        ((r[2] as u64) << 32) | r[3] as u64,
    );
    let mut extra = ExtraBits::new(seed, stream, step, cell);
    let mut more = || extra.next();
    [
        ziggurat_normal(first, &mut more),
        ziggurat_normal(second, &mut more),
    ]
}

/// The standard normal pair of step `step` of a run whose Brownian path is
/// shared with a run `refinement` times finer (same seed, time step
/// `dt / refinement`): `(xi'_{k s} + ... + xi'_{k s + k - 1}) / sqrt(k)`
/// with `k = refinement` and `xi'` the fine run's [`normal_pair`] draws.
/// The sum of `k` independent standard normals over `sqrt(k)` is again
/// exactly standard normal, so each run on its own has the law of an
/// uncoupled run; together they sample the same Wiener path `W(t)`, and the
/// difference of an observable between them estimates the time-step error
/// without the path-to-path variance (a coupled estimator). `refinement = 1`
/// is [`normal_pair`] itself, bit for bit.
#[inline]
pub fn coarse_normal_pair(
    seed: u64,
    stream: Stream,
    step: u64,
    cell: u32,
    refinement: u32,
) -> [f64; 2] {
    if refinement == 1 {
        return normal_pair(seed, stream, step, cell);
    }
    let first = step * u64::from(refinement);
    let mut sum = [0.0; 2];
    for fine in first..first + u64::from(refinement) {
        let xi = normal_pair(seed, stream, fine, cell);
        sum[0] += xi[0];
        sum[1] += xi[1];
    }
    let scale = f64::from(refinement).sqrt().recip();
    [sum[0] * scale, sum[1] * scale]
}

/// Further random words for one key: Philox blocks at counters whose stream
/// word carries an attempt number (streams use only the low byte).
struct ExtraBits {
    seed: u64,
    stream: u32,
    step: u64,
    cell: u32,
    attempt: u32,
    block: [u32; 4],
    used: usize,
}

impl ExtraBits {
    #[inline]
    fn new(seed: u64, stream: Stream, step: u64, cell: u32) -> Self {
        Self {
            seed,
            stream: stream as u32,
            step,
            cell,
            attempt: 0,
            block: [0; 4],
            used: 2,
        }
    }

    fn next(&mut self) -> u64 {
        if self.used == 2 {
            self.attempt += 1;
            self.block = philox4x32_10(
                [
                    self.cell,
                    self.step as u32,
                    (self.step >> 32) as u32,
                    self.stream | (self.attempt << 8),
                ],
                [self.seed as u32, (self.seed >> 32) as u32],
            );
            self.used = 0;
        }
        let word =
            ((self.block[2 * self.used] as u64) << 32) | self.block[2 * self.used + 1] as u64;
        self.used += 1;
        word
    }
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

    /// The standard normal CDF, from erfc by W. J. Cody's rational
    /// approximations would be overkill here: Abramowitz and Stegun 7.1.26
    /// (absolute error below 1.5e-7) is far below the test's resolution.
    fn normal_cdf(x: f64) -> f64 {
        let z = x.abs() / std::f64::consts::SQRT_2;
        let t = 1.0 / (1.0 + 0.327_591_1 * z);
        let poly = t
            * (0.254_829_592
                + t * (-0.284_496_736
                    + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
        let erfc = poly * (-z * z).exp();
        if x >= 0.0 {
            1.0 - 0.5 * erfc
        } else {
            0.5 * erfc
        }
    }

    #[test]
    fn ziggurat_matches_the_normal_distribution() {
        // Kolmogorov-Smirnov against the exact CDF: with 4e6 draws the 1%
        // critical distance is 8.2e-4; an error in a table, a wedge or the
        // tail moves the CDF by more.
        let mut x: Vec<f64> = (0..2_000_000u32)
            .flat_map(|i| normal_pair(7, Stream::Translation, u64::from(i / 1000), i % 1000))
            .collect();
        x.sort_by(f64::total_cmp);
        let n = x.len() as f64;
        let d = x
            .iter()
            .enumerate()
            .map(|(k, &v)| {
                let c = normal_cdf(v);
                (c - k as f64 / n).abs().max(((k + 1) as f64 / n - c).abs())
            })
            .fold(0.0, f64::max);
        assert!(d < 8.2e-4, "KS distance {d}");
        // The tail beyond r = 3.4426 (drawn by the slow path): expected
        // 2 (1 - Phi(r)) n = 2306 +- 48.
        let tail = x.iter().filter(|v| v.abs() > TAIL_START).count() as f64;
        let expected = 2.0 * (1.0 - normal_cdf(TAIL_START)) * n;
        assert!(
            (tail - expected).abs() < 5.0 * expected.sqrt(),
            "tail {tail} vs {expected}"
        );
        // Chi-square on 120 bins of width 0.05 over [-3, 3] plus the two
        // tails (df = 121, 0.1% critical value 170): resolves each layer's
        // rectangle and wedge.
        let edges: Vec<f64> = (0..=120).map(|k| -3.0 + 0.05 * k as f64).collect();
        let mut counts = vec![0.0; edges.len() + 1];
        for &v in &x {
            counts[edges.partition_point(|&e| e <= v)] += 1.0;
        }
        let chi2: f64 = (0..counts.len())
            .map(|b| {
                let lo = if b == 0 {
                    0.0
                } else {
                    normal_cdf(edges[b - 1])
                };
                let hi = if b == edges.len() {
                    1.0
                } else {
                    normal_cdf(edges[b])
                };
                let e = (hi - lo) * n;
                (counts[b] - e).powi(2) / e
            })
            .sum();
        assert!(chi2 < 170.0, "chi-square {chi2} on 121 degrees of freedom");
        // The tail's shape: E[|x| - r | |x| > r] = phi(r) / (1 - Phi(r)) - r.
        let excess: Vec<f64> = x
            .iter()
            .filter(|v| v.abs() > TAIL_START)
            .map(|v| v.abs() - TAIL_START)
            .collect();
        let mean = excess.iter().sum::<f64>() / excess.len() as f64;
        let phi = (-0.5 * TAIL_START * TAIL_START).exp() / (2.0 * std::f64::consts::PI).sqrt();
        let exact = phi / (1.0 - normal_cdf(TAIL_START)) - TAIL_START;
        assert!((mean - exact).abs() < 0.03, "tail excess {mean} vs {exact}");
        // Beyond 4.5 sigma: expected 27.
        let far = x.iter().filter(|v| v.abs() > 4.5).count();
        assert!((10..=50).contains(&far), "{far} draws beyond 4.5");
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

    #[test]
    fn four_and_eight_lane_normals_are_the_single_ones() {
        let wide = vmsoft_geometry::wide_lanes();
        // Enough cells that every lane meets the ziggurat's slow path.
        let mut slow = [0usize; 4];
        for (seed, step) in [
            (0u64, 0u64),
            (7, 1),
            (u64::MAX, u64::MAX - 3),
            (0x1234_5678_9abc, 1 << 40),
        ] {
            for first in (0..2000u32).chain([u32::MAX - 3]) {
                let cells = [first, first + 1, first.wrapping_mul(7) / 3, first ^ 0x5555];
                for stream in [Stream::Translation, Stream::Rotation] {
                    let blocks = philox_four(seed, stream, step, cells, wide);
                    let pairs = normal_pairs(seed, stream, step, cells, wide);
                    let eight = [3, 2, 1, 0, 0, 1, 2, 3].map(|j| cells[j]);
                    let pairs8 = normal_pairs8(seed, stream, step, eight, wide);
                    for (j, pair) in pairs8.iter().enumerate() {
                        let single = normal_pair(seed, stream, step, eight[j]);
                        assert_eq!(pair.map(f64::to_bits), single.map(f64::to_bits));
                    }
                    for j in 0..4 {
                        assert_eq!(blocks[j], philox(seed, stream, step, cells[j]));
                        let single = normal_pair(seed, stream, step, cells[j]);
                        assert_eq!(pairs[j].map(f64::to_bits), single.map(f64::to_bits));
                        let b = blocks[j];
                        let words = [
                            ((b[0] as u64) << 32) | b[1] as u64,
                            ((b[2] as u64) << 32) | b[3] as u64,
                        ];
                        let z = ziggurat();
                        slow[j] += words
                            .iter()
                            .filter(|&&w| {
                                let layer = (w & (LAYERS as u64 - 1)) as usize;
                                symmetric_unit(w).abs() >= z.ratio[layer]
                            })
                            .count();
                    }
                }
            }
        }
        assert!(
            slow.iter().all(|&count| count > 50),
            "slow draws per lane: {slow:?}"
        );
    }
}
