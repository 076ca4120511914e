//! Softness analysis of Voronoi-model runs (the paper's Sec. II-IV and
//! Appendix; `docs/physics.md` sec. 4-8): which cells take part in T1
//! rearrangements, what their local structure looks like, and how much that
//! structure tells about the rearrangements.
//!
//! The crate works on in-memory arrays only (positions, image counters, T1
//! logs); reading trajectories and writing reports belongs to `vmsoft-study`,
//! which the CLI and the Python module call. In the order of the study:
//!
//! 1. [`rearrangements`]: per-cell T1 participation times from the engine's
//!    exact flip log, with a flip-back filter, the rate `<P_R>`, and the hop
//!    indicator `P_h(i; t)`;
//! 2. [`features`]: the 34 structure features of the Appendix (24 radial
//!    functions, 10 Voronoi features) and the comparison descriptors
//!    (`p`, `p_hn`, mean neighbour `p`, `l_min`);
//! 3. [`training`]: balanced rearranging / non-rearranging training sets
//!    from T1 or hop labels;
//! 4. [`svm`]: standardisation, the dual coordinate descent linear SVM
//!    (Hsieh et al. 2008), stratified cross-validation, choice of `C`;
//! 5. [`softness`]: the softness model `S = w . z + b` and its JSON file;
//! 6. [`information`]: `P(S)`, `P_R(S)` with binomial errors, entropies,
//!    `I_X`, isoconfigurational information with its finite-M correction,
//!    correlations;
//! 7. [`arrhenius`]: `ln P_R(S) = Sigma(S) - DeltaE(S)/T` fits over runs;
//! 8. [`relaxation`]: `F_s(k, t)`, `Q(t)`, cage-relative variants, `tau_alpha`.

mod error;
pub mod random;

pub mod arrhenius;
mod bessel_table;
pub mod features;
pub mod information;
pub mod rearrangements;
pub mod relaxation;
pub mod softness;
pub mod svm;
pub mod training;

pub use error::AnalysisError;
