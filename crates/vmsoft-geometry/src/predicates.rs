//! Exact geometric predicates with a floating-point filter and a symbolic
//! perturbation for ties.
//!
//! Each predicate first evaluates the plain f64 determinant with Shewchuk's
//! static error bound ("Adaptive Precision Floating-Point Arithmetic and Fast
//! Robust Geometric Predicates", 1997, bounds A); only when the sign is not
//! certified does it call the adaptive exact predicate of the `robust` crate.
//!
//! Cocircular ties are broken by perturbing the lifting map: point `p` is
//! lifted to `(x, y, x^2 + y^2 + eps^rank(p))`, where points later in the
//! lexicographic order of their coordinates get the larger perturbation
//! (Devillers and Teillaud 2011, for the 2D case). The order is invariant
//! under a common translation, so all periodic images of four points agree.

use robust::Coord;

const EPS: f64 = f64::EPSILON * 0.5;
/// Shewchuk's bound A for [`orient2d`]'s filter, relative to the sum of
/// the magnitudes of its two products.
pub(crate) const CCW_ERRBOUND_A: f64 = (3.0 + 16.0 * EPS) * EPS;
const ICC_ERRBOUND_A: f64 = (10.0 + 96.0 * EPS) * EPS;

#[inline]
fn coord(p: [f64; 2]) -> Coord<f64> {
    Coord { x: p[0], y: p[1] }
}

/// Orientation of `(a, b, c)`: positive if counter-clockwise, negative if
/// clockwise, zero if collinear. The sign is exact.
#[inline]
pub fn orient2d(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    let det_left = (a[0] - c[0]) * (b[1] - c[1]);
    let det_right = (a[1] - c[1]) * (b[0] - c[0]);
    let det = det_left - det_right;
    let bound = CCW_ERRBOUND_A * (det_left.abs() + det_right.abs());
    if det > bound || -det > bound {
        return det;
    }
    robust::orient2d(coord(a), coord(b), coord(c))
}

/// Exact in-circle determinant: positive if `d` lies strictly inside the
/// circle through the counter-clockwise triangle `(a, b, c)`, zero if on it.
#[inline]
pub fn incircle(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> f64 {
    let adx = a[0] - d[0];
    let ady = a[1] - d[1];
    let bdx = b[0] - d[0];
    let bdy = b[1] - d[1];
    let cdx = c[0] - d[0];
    let cdy = c[1] - d[1];
    let bdxcdy = bdx * cdy;
    let cdxbdy = cdx * bdy;
    let alift = adx * adx + ady * ady;
    let cdxady = cdx * ady;
    let adxcdy = adx * cdy;
    let blift = bdx * bdx + bdy * bdy;
    let adxbdy = adx * bdy;
    let bdxady = bdx * ady;
    let clift = cdx * cdx + cdy * cdy;
    let det = alift * (bdxcdy - cdxbdy) + blift * (cdxady - adxcdy) + clift * (adxbdy - bdxady);
    let permanent = (bdxcdy.abs() + cdxbdy.abs()) * alift
        + (cdxady.abs() + adxcdy.abs()) * blift
        + (adxbdy.abs() + bdxady.abs()) * clift;
    let bound = ICC_ERRBOUND_A * permanent;
    if det > bound || -det > bound {
        return det;
    }
    robust::incircle(coord(a), coord(b), coord(c), coord(d))
}

/// Lexicographic "greater than" on coordinates: the total order of the perturbation.
#[inline]
fn lex_greater(p: [f64; 2], q: [f64; 2]) -> bool {
    p[0] > q[0] || (p[0] == q[0] && p[1] > q[1])
}

/// Whether `d` is inside the circle through the counter-clockwise triangle
/// `(a, b, c)` under the symbolic perturbation of the lifting map. Never ties:
/// for four distinct points exactly one of "inside" and "outside" holds, and
/// the answer is the same for every periodic image of the four points.
#[inline]
pub fn in_circle_perturbed(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> bool {
    let det = incircle(a, b, c, d);
    if det != 0.0 {
        return det > 0.0;
    }
    in_circle_tie_break(a, b, c, d)
}

/// The perturbed determinant is `sum_p eps_p * coef_p` with `coef_a = O(b,c,d)`,
/// `coef_b = O(c,a,d)`, `coef_c = O(a,b,d)`, `coef_d = -O(a,b,c)`; the point
/// last in lexicographic order dominates, then the next, and so on.
#[cold]
fn in_circle_tie_break(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> bool {
    let mut order = [(a, 0u8), (b, 1), (c, 2), (d, 3)];
    order.sort_by(|x, y| {
        if lex_greater(x.0, y.0) {
            std::cmp::Ordering::Less
        } else if lex_greater(y.0, x.0) {
            std::cmp::Ordering::Greater
        } else {
            std::cmp::Ordering::Equal
        }
    });
    for &(_, which) in &order {
        let coefficient = match which {
            0 => orient2d(b, c, d),
            1 => orient2d(c, a, d),
            2 => orient2d(a, b, d),
            _ => -orient2d(a, b, c),
        };
        if coefficient != 0.0 {
            return coefficient > 0.0;
        }
    }
    // Only reachable if a, b, c are collinear, which callers exclude.
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orientation_signs() {
        assert!(orient2d([0.0, 0.0], [1.0, 0.0], [0.0, 1.0]) > 0.0);
        assert!(orient2d([0.0, 0.0], [0.0, 1.0], [1.0, 0.0]) < 0.0);
        assert_eq!(orient2d([0.0, 0.0], [1.0, 1.0], [2.0, 2.0]), 0.0);
        // Nearly collinear: the filter must defer to the exact predicate.
        let a = [0.5, 0.5];
        let b = [12.0, 12.0];
        let c = [24.0, 24.0 + 2f64.powi(-48)];
        assert!(orient2d(a, b, c) > 0.0);
    }

    #[test]
    fn incircle_exact_on_unit_square() {
        let (a, b, c, d) = ([0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]);
        assert_eq!(incircle(a, b, c, d), 0.0);
        assert!(incircle(a, b, c, [0.5, 0.5]) > 0.0);
        assert!(incircle(a, b, c, [2.0, 2.0]) < 0.0);
    }

    #[test]
    fn perturbation_is_antisymmetric_across_the_diagonal() {
        // The square's two diagonals: exactly one of them must be chosen.
        let (a, b, c, d) = ([0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]);
        let flip_ac = in_circle_perturbed(a, b, c, d); // edge a-c illegal?
        let flip_bd = in_circle_perturbed(b, c, d, a); // edge b-d illegal?
        assert_ne!(flip_ac, flip_bd);
        // The same answer through a translated copy (periodic image).
        let s = |p: [f64; 2]| [p[0] + 32.0, p[1] - 64.0];
        assert_eq!(flip_ac, in_circle_perturbed(s(a), s(b), s(c), s(d)));
        // And invariant under the cyclic rotation of the triangle.
        assert_eq!(flip_ac, in_circle_perturbed(b, c, a, d));
        assert_eq!(flip_ac, in_circle_perturbed(c, a, b, d));
    }

    #[test]
    fn perturbation_is_consistent_on_regular_hexagon() {
        // Six cocircular points: every triangulation choice must be coherent,
        // i.e. for any 4 of them exactly one diagonal of their quad is legal.
        let pts: Vec<[f64; 2]> = (0..6)
            .map(|k| {
                let t = std::f64::consts::PI / 3.0 * k as f64;
                [(t.cos() * 1024.0).round(), (t.sin() * 1024.0).round()]
            })
            .collect();
        for i in 0..6 {
            for j in i + 1..6 {
                for k in j + 1..6 {
                    for l in k + 1..6 {
                        let (a, b, c, d) = (pts[i], pts[j], pts[k], pts[l]);
                        if orient2d(a, b, c) > 0.0 && orient2d(a, c, d) > 0.0 {
                            let ac_illegal = in_circle_perturbed(a, b, c, d);
                            let bd_illegal = in_circle_perturbed(b, c, d, a);
                            assert_ne!(ac_illegal, bd_illegal);
                        }
                    }
                }
            }
        }
    }
}
