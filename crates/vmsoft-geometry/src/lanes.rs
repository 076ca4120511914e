//! Four-lane AVX2 (and eight-lane AVX-512) builds of the per-step kernels,
//! chosen at run time.
//!
//! The hot passes of a time step (the Delaunay sweep here, the force passes
//! in vmsoft-dynamics) each have a portable kernel and an AVX2 build of it
//! that processes four triangles or polygon vertices per instruction; the
//! polygon kernel also has an AVX-512 build, eight vertices (a whole cell)
//! per instruction. All builds perform the same IEEE-754 operations in the
//! same order, never a fused multiply-add, so a run gives the same bits on
//! every x86-64 machine with or without AVX2 or AVX-512, and on other
//! architectures (checked by unit tests that compare the builds bit for bit,
//! and by the known-answer test run again with `VMSOFT_SIMD=avx2` and
//! `VMSOFT_SIMD=baseline`).

/// Whether the AVX2 builds may run: the CPU has AVX2 and the environment
/// variable `VMSOFT_SIMD` is not `baseline` (which forces the portable
/// kernels, to check that they give the same bits). Decided once per
/// process.
pub fn wide_lanes() -> bool {
    static WIDE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *WIDE.get_or_init(|| {
        let baseline = std::env::var("VMSOFT_SIMD").is_ok_and(|v| v == "baseline");
        #[cfg(target_arch = "x86_64")]
        let avx2 = std::arch::is_x86_feature_detected!("avx2");
        #[cfg(not(target_arch = "x86_64"))]
        let avx2 = false;
        avx2 && !baseline
    })
}

/// Whether the eight-lane AVX-512 builds may run (where a kernel has one):
/// [`wide_lanes`] holds, the CPU has AVX-512F, and `VMSOFT_SIMD` is not
/// `avx2` (which keeps the four-lane builds, to compare the two). Decided
/// once per process.
pub fn avx512_lanes() -> bool {
    static AVX512: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *AVX512.get_or_init(|| {
        let avx2_only = std::env::var("VMSOFT_SIMD").is_ok_and(|v| v == "avx2");
        #[cfg(target_arch = "x86_64")]
        let avx512 = std::arch::is_x86_feature_detected!("avx512f");
        #[cfg(not(target_arch = "x86_64"))]
        let avx512 = false;
        wide_lanes() && avx512 && !avx2_only
    })
}

/// Which build of the per-step kernels runs. All builds perform the same
/// operations in the same order, so they give the same bits; a kernel
/// without an eight-lane build runs its AVX2 build under [`Self::Avx512`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KernelBuild {
    /// The portable kernels, as the compiler vectorises them.
    Portable,
    /// Four lanes per register.
    Avx2,
    /// Eight lanes per register.
    Avx512,
}

impl KernelBuild {
    /// The widest build that this CPU and `VMSOFT_SIMD` allow
    /// ([`wide_lanes`], [`avx512_lanes`]).
    pub fn detect() -> Self {
        if avx512_lanes() {
            Self::Avx512
        } else if wide_lanes() {
            Self::Avx2
        } else {
            Self::Portable
        }
    }
}

/// Register helpers shared by the AVX2 kernels (safe to call only from code
/// compiled with AVX2, such as the kernels themselves).
#[cfg(target_arch = "x86_64")]
pub mod avx2 {
    use std::arch::x86_64::*;

    /// The point `v` as one register.
    ///
    /// # Safety
    /// Only on a CPU with AVX2 ([`super::wide_lanes`]).
    #[inline]
    #[target_feature(enable = "avx2")]
    pub fn pair(v: &[f64; 2]) -> __m128d {
        // SAFETY: `v` is two contiguous f64.
        unsafe { _mm_loadu_pd(v.as_ptr()) }
    }

    /// Registers `(x, y)` of four points given as `[x, y]` registers, lane
    /// `j` holding point `j`.
    ///
    /// # Safety
    /// Only on a CPU with AVX2 ([`super::wide_lanes`]).
    #[inline]
    #[target_feature(enable = "avx2")]
    pub fn lanes_of(points: [__m128d; 4]) -> (__m256d, __m256d) {
        let a = _mm256_set_m128d(points[1], points[0]);
        let b = _mm256_set_m128d(points[3], points[2]);
        // [x0 x2 x1 x3] -> [x0 x1 x2 x3]
        let x = _mm256_permute4x64_pd::<0b11_01_10_00>(_mm256_unpacklo_pd(a, b));
        let y = _mm256_permute4x64_pd::<0b11_01_10_00>(_mm256_unpackhi_pd(a, b));
        (x, y)
    }

    /// Four lane registers `[a, b, c, d]` as four records: record `j` is
    /// `[a_j, b_j, c_j, d_j]`.
    ///
    /// # Safety
    /// Only on a CPU with AVX2 ([`super::wide_lanes`]).
    #[inline]
    #[target_feature(enable = "avx2")]
    pub fn transpose(rows: [__m256d; 4]) -> [__m256d; 4] {
        let [a, b, c, d] = rows;
        let (t0, t1) = (_mm256_unpacklo_pd(a, b), _mm256_unpackhi_pd(a, b));
        let (t2, t3) = (_mm256_unpacklo_pd(c, d), _mm256_unpackhi_pd(c, d));
        [
            _mm256_permute2f128_pd::<0x20>(t0, t2),
            _mm256_permute2f128_pd::<0x20>(t1, t3),
            _mm256_permute2f128_pd::<0x31>(t0, t2),
            _mm256_permute2f128_pd::<0x31>(t1, t3),
        ]
    }

    /// Four records of three points, record `j` being
    /// `[(x0_j, y0_j), (x1_j, y1_j), (x2_j, y2_j)]` of the six lane registers
    /// `lanes = [x0, y0, x1, y1, x2, y2]`; `records` has four entries.
    ///
    /// # Safety
    /// Only on a CPU with AVX2 ([`super::wide_lanes`]).
    #[inline]
    #[target_feature(enable = "avx2")]
    pub fn store_records(records: &mut [[[f64; 2]; 3]], lanes: [__m256d; 6]) {
        assert!(records.len() == 4);
        let [x0, y0, x1, y1, x2, y2] = lanes;
        let heads = transpose([x0, y0, x1, y1]);
        let (even, odd) = (_mm256_unpacklo_pd(x2, y2), _mm256_unpackhi_pd(x2, y2));
        let tails = [
            _mm256_castpd256_pd128(even),
            _mm256_castpd256_pd128(odd),
            _mm256_extractf128_pd::<1>(even),
            _mm256_extractf128_pd::<1>(odd),
        ];
        for ((record, head), tail) in records.iter_mut().zip(heads).zip(tails) {
            let record = record.as_mut_ptr().cast::<f64>();
            // SAFETY: a record is six contiguous f64.
            unsafe {
                _mm256_storeu_pd(record, head);
                _mm_storeu_pd(record.add(4), tail);
            }
        }
    }

    /// Four triangles' circumcentres and the products on the way, lane `j`
    /// for triangle `j`, as [`crate::CircumcentreFrame`] computes one,
    /// operation for operation (so the same bits): with corner 0 at the
    /// origin, `b` and `e` the other two corners,
    /// `u = N / (2 Dh)`, `N = (e_y |b|^2 - b_y |e|^2, b_x |e|^2 - e_x |b|^2)`,
    /// `Dh = b_x e_y - b_y e_x`.
    #[derive(Clone, Copy)]
    pub struct Circumcentres {
        /// Corners 0, 1 and 2, `(x, y)` each.
        pub corners: [(__m256d, __m256d); 3],
        /// Corner 1 minus corner 0.
        pub b: (__m256d, __m256d),
        /// Corner 2 minus corner 0.
        pub e: (__m256d, __m256d),
        /// `|b|^2`.
        pub bb: __m256d,
        /// `|e|^2`.
        pub ee: __m256d,
        /// `Dh = b_x e_y - b_y e_x`.
        pub half_det: __m256d,
        /// `1/D = 0.5 / Dh`.
        pub inv_d: __m256d,
        /// `N`.
        pub numerator: (__m256d, __m256d),
        /// `u = N (1/D)`, relative to corner 0.
        pub u: (__m256d, __m256d),
    }

    /// [`Circumcentres`] of the four triangles with corner coordinates
    /// `coords`.
    ///
    /// # Safety
    /// Only on a CPU with AVX2 ([`super::wide_lanes`]).
    #[inline]
    #[target_feature(enable = "avx2")]
    pub fn circumcentres(coords: &[[[f64; 2]; 3]; 4]) -> Circumcentres {
        let [a, b, c, d] = coords;
        let corners =
            [0, 1, 2].map(|k| lanes_of([pair(&a[k]), pair(&b[k]), pair(&c[k]), pair(&d[k])]));
        let [(c0x, c0y), (c1x, c1y), (c2x, c2y)] = corners;
        let (sub, add, mul) = (_mm256_sub_pd, _mm256_add_pd, _mm256_mul_pd);
        let (bx, by) = (sub(c1x, c0x), sub(c1y, c0y));
        let (ex, ey) = (sub(c2x, c0x), sub(c2y, c0y));
        let bb = add(mul(bx, bx), mul(by, by));
        let ee = add(mul(ex, ex), mul(ey, ey));
        let half_det = sub(mul(bx, ey), mul(by, ex));
        let inv_d = _mm256_div_pd(_mm256_set1_pd(0.5), half_det);
        let (nx, ny) = (sub(mul(ey, bb), mul(by, ee)), sub(mul(bx, ee), mul(ex, bb)));
        Circumcentres {
            corners,
            b: (bx, by),
            e: (ex, ey),
            bb,
            ee,
            half_det,
            inv_d,
            numerator: (nx, ny),
            u: (mul(nx, inv_d), mul(ny, inv_d)),
        }
    }

    /// `|v|` in every lane (the sign bit cleared, as `f64::abs`).
    ///
    /// # Safety
    /// Only on a CPU with AVX2 ([`super::wide_lanes`]).
    #[inline]
    #[target_feature(enable = "avx2")]
    pub fn abs(v: __m256d) -> __m256d {
        _mm256_andnot_pd(_mm256_set1_pd(-0.0), v)
    }
}

/// Register helpers shared by the AVX-512 kernels (safe to call only from
/// code compiled with AVX-512F, such as the kernels themselves).
#[cfg(target_arch = "x86_64")]
pub mod avx512 {
    use std::arch::x86_64::*;

    /// Registers `(x, y)` of eight points given as `[x, y]` registers, lane
    /// `j` holding point `j`.
    ///
    /// # Safety
    /// Only on a CPU with AVX-512F ([`super::avx512_lanes`]).
    #[inline]
    #[target_feature(enable = "avx512f,avx2")]
    pub fn lanes_of(points: [__m128d; 8]) -> (__m512d, __m512d) {
        let four = |q: &[__m128d]| {
            _mm512_insertf64x4::<1>(
                _mm512_castpd256_pd512(_mm256_set_m128d(q[1], q[0])),
                _mm256_set_m128d(q[3], q[2]),
            )
        };
        // [x0 y0 .. x3 y3] and [x4 y4 .. x7 y7] into x and y registers.
        let (low, high) = (four(&points[..4]), four(&points[4..]));
        let x = _mm512_permutex2var_pd(low, _mm512_set_epi64(14, 12, 10, 8, 6, 4, 2, 0), high);
        let y = _mm512_permutex2var_pd(low, _mm512_set_epi64(15, 13, 11, 9, 7, 5, 3, 1), high);
        (x, y)
    }

    /// Lanes `0..4` and `4..8` of `v`.
    ///
    /// # Safety
    /// Only on a CPU with AVX-512F ([`super::avx512_lanes`]).
    #[inline]
    #[target_feature(enable = "avx512f,avx2")]
    pub fn halves(v: __m512d) -> [__m256d; 2] {
        [_mm512_castpd512_pd256(v), _mm512_extractf64x4_pd::<1>(v)]
    }
}
