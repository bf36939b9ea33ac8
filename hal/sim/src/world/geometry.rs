//! Plain 2D geometry on the floor plan, points and vectors as `[x, y]` in metres: the
//! products, segment intersection and point-to-segment distance the world's validation is
//! built from.

/// 2D cross product.
#[inline]
pub(crate) fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

/// 2D difference `a - b`.
#[inline]
pub(super) fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

/// 2D dot product.
#[inline]
pub(super) fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// Where segments p0-p1 and q0-q1 intersect (a touching endpoint counts), if they do.
pub(crate) fn segment_intersection(
    p0: [f64; 2],
    p1: [f64; 2],
    q0: [f64; 2],
    q1: [f64; 2],
) -> Option<[f64; 2]> {
    let r = sub(p1, p0);
    let s = sub(q1, q0);
    let denom = cross(r, s);
    let qp = sub(q0, p0);
    const EPS: f64 = 1e-12;
    if denom.abs() < EPS {
        // Parallel: collinear overlap is an intersection too.
        if cross(qp, r).abs() > 1e-9 {
            return None;
        }
        let rr = dot(r, r).max(EPS);
        let t0 = dot(qp, r) / rr;
        let t1 = dot(sub(q1, p0), r) / rr;
        let (lo, hi) = (t0.min(t1), t0.max(t1));
        if hi < 0.0 || lo > 1.0 {
            return None;
        }
        let t = lo.max(0.0);
        return Some([p0[0] + t * r[0], p0[1] + t * r[1]]);
    }
    let t = cross(qp, s) / denom;
    let u = cross(qp, r) / denom;
    (-1e-12..=1.0 + 1e-12)
        .contains(&t)
        .then_some(())
        .filter(|_| (-1e-12..=1.0 + 1e-12).contains(&u))
        .map(|_| [p0[0] + t * r[0], p0[1] + t * r[1]])
}

/// Distance from point `p` to segment a-b, metres.
pub(crate) fn point_segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let e = sub(b, a);
    let ee = dot(e, e);
    let t = if ee > 0.0 {
        (dot(sub(p, a), e) / ee).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let c = [a[0] + t * e[0], a[1] + t * e[1]];
    let d = sub(p, c);
    dot(d, d).sqrt()
}
