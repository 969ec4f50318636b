//! The order in which a sweep runs the grid's v^4 combinations, LANES consecutive ones to a
//! bundle. First a coarse sub-grid: it finds a good K-th best early, so that the rest are
//! abandoned from their first samples on. Then the rest, bundled along the gain over which
//! the coarse sub-grid's lifetimes (samples run before a combination ended) change least: a
//! bundle steps until its last lane ends, so lanes that end together waste least. Which gain
//! that is depends on the experiment (with the lab's camera noise, set1's lanes end at very
//! different times along delta and close together along gamma); the order changes nothing of
//! what a sweep finds (`formation::sweep`: the top K is independent of it).

/// A combination's place in the grid by its four gains' value indices (alpha, beta, gamma,
/// delta), alpha varying slowest: the index `formation::sweep::combination` reads.
pub fn index_of(v: usize, digits: [usize; 4]) -> usize {
    ((digits[0] * v + digits[1]) * v + digits[2]) * v + digits[3]
}

/// The value indices of combination `i`.
#[cfg(test)]
pub fn digits_of(v: usize, i: usize) -> [usize; 4] {
    [i / (v * v * v), (i / (v * v)) % v, (i / v) % v, i % v]
}

/// The coarse sub-grid: up to 3 value indices per gain, spread over the v values.
pub fn coarse_picks(v: usize) -> Vec<usize> {
    let c = v.min(3);
    (0..c).map(|j| ((2 * j + 1) * v) / (2 * c)).collect()
}

/// The coarse sub-grid's combinations, in grid order.
pub fn coarse(v: usize, picks: &[usize]) -> Vec<usize> {
    let c = picks.len();
    let at = |p: usize| [p / (c * c * c), (p / (c * c)) % c, (p / c) % c, p % c];
    (0..c.pow(4))
        .map(|p| index_of(v, at(p).map(|j| picks[j])))
        .collect()
}

/// How many combinations of the other three gains make one slab of the rest: the rest is
/// made and run a slab at a time, so that its order takes memory of a slab (4,096 x v
/// indices), not of the grid (200^4 indices would be 12.8 GB).
pub const SLAB: usize = 4096;

/// The rest (every combination not on the coarse sub-grid, gain `fastest` (0 alpha .. 3
/// delta) varying fastest and the other three in grid order), slab by slab: `outer` counts
/// the combinations of the other three gains, v^3 in all.
pub fn rest_slab(
    v: usize,
    picks: &[usize],
    fastest: usize,
    outer: std::ops::Range<usize>,
) -> Vec<usize> {
    let slow: Vec<usize> = (0..4).filter(|&g| g != fastest).collect();
    let mut out = Vec::with_capacity(outer.len() * v);
    for outer in outer {
        let mut d = [0; 4];
        (d[slow[0]], d[slow[1]], d[slow[2]]) = (outer / (v * v), (outer / v) % v, outer % v);
        for f in 0..v {
            d[fastest] = f;
            if !d.iter().all(|x| picks.contains(x)) {
                out.push(index_of(v, d));
            }
        }
    }
    out
}

/// The whole rest at once (`rest_slab` over every slab), for the tests.
#[cfg(test)]
fn rest(v: usize, picks: &[usize], fastest: usize) -> Vec<usize> {
    rest_slab(v, picks, fastest, 0..v * v * v)
}

/// The gain (0 alpha .. 3 delta) along which `lifetime` changes least between neighbouring
/// points of a c^4 sub-grid (`lifetime(p)`, p: the point's indices into the picks, each
/// 0..c): the sum over the neighbours along it of the absolute difference. Ties go to the
/// later gain (delta first: the grid's own order).
pub fn steadiest_gain(c: usize, lifetime: impl Fn([usize; 4]) -> f64) -> usize {
    let mut change = [0.0f64; 4];
    for p in 0..c.pow(4) {
        let at = [p / (c * c * c), (p / (c * c)) % c, (p / c) % c, p % c];
        for (g, sum) in change.iter_mut().enumerate() {
            if at[g] + 1 < c {
                let mut next = at;
                next[g] += 1;
                *sum += (lifetime(next) - lifetime(at)).abs();
            }
        }
    }
    (0..4)
        .rev()
        .fold(3, |best, g| if change[g] < change[best] { g } else { best })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Truth: the definition. The coarse combinations and the rest, for any gain bundled
    /// fastest, are every combination once; in the rest, consecutive combinations that differ
    /// in the fastest gain only follow its values upwards.
    #[test]
    fn the_coarse_and_the_rest_cover_the_grid_once() {
        for v in [1, 2, 5, 7] {
            let picks = coarse_picks(v);
            let first = coarse(v, &picks);
            assert_eq!(first.len(), picks.len().pow(4));
            for fastest in 0..4 {
                let rest = rest(v, &picks, fastest);
                let mut all: Vec<usize> = first.iter().chain(&rest).copied().collect();
                all.sort();
                assert_eq!(
                    all,
                    (0..v.pow(4)).collect::<Vec<_>>(),
                    "v {v}, gain {fastest}"
                );
                for w in rest.windows(2) {
                    let (a, b) = (digits_of(v, w[0]), digits_of(v, w[1]));
                    let same_run = (0..4).all(|g| g == fastest || a[g] == b[g]);
                    if same_run {
                        assert!(b[fastest] > a[fastest], "v {v}: {a:?} then {b:?}");
                    }
                }
            }
        }
    }

    /// Truth: the definition: slabs of any size, concatenated, are the whole rest; the coarse
    /// sub-grid made from its picks is the grid's combinations whose every gain is a pick.
    #[test]
    fn slabs_make_the_rest_and_picks_make_the_coarse_sub_grid() {
        let (v, picks) = (7, coarse_picks(7));
        for fastest in 0..4 {
            for slab in [1, 5, 49, 343, 1000] {
                let mut joined = vec![];
                for start in (0..v * v * v).step_by(slab) {
                    let end = (start + slab).min(v * v * v);
                    joined.extend(rest_slab(v, &picks, fastest, start..end));
                }
                assert_eq!(joined, rest(v, &picks, fastest), "slab {slab}");
            }
        }
        let on = |i: &usize| digits_of(v, *i).iter().all(|d| picks.contains(d));
        let want: Vec<usize> = (0..v.pow(4)).filter(on).collect();
        assert_eq!(coarse(v, &picks), want);
    }

    /// Truth: worked by hand. v = 5: picks 0, 2, 4 (the values' 1st, 3rd and 5th); index_of
    /// and digits_of are inverse; with delta fastest the rest is in grid order.
    #[test]
    fn picks_and_indices_by_hand() {
        assert_eq!(coarse_picks(5), [0, 2, 4]);
        assert_eq!(coarse_picks(2), [0, 1]);
        assert_eq!(coarse_picks(30), [5, 15, 25]);
        assert_eq!(index_of(5, [1, 2, 3, 4]), 125 + 2 * 25 + 3 * 5 + 4);
        assert_eq!(digits_of(5, 194), [1, 2, 3, 4]);
        let picks = coarse_picks(5);
        let rest = rest(5, &picks, 3);
        assert!(rest.windows(2).all(|w| w[0] < w[1]));
        // gamma fastest: (0,0,g,0) for g = 1, 3 (0, 2, 4 are coarse), then (0,0,g,1)
        let by_gamma = super::rest(5, &picks, 2);
        assert_eq!(&by_gamma[..7], &[5, 15, 1, 6, 11, 16, 21]);
    }

    /// Truth: by construction. A lifetime that depends on one gain only changes along that
    /// gain and no other: the steadiest is any other, the tie going to the latest (delta,
    /// or gamma when delta is the one that changes). A constant lifetime: delta.
    #[test]
    fn the_steadiest_gain_is_one_the_lifetimes_do_not_change_along() {
        for moving in 0..4 {
            let got = steadiest_gain(3, |p| 100.0 * p[moving] as f64);
            assert_eq!(got, if moving == 3 { 2 } else { 3 }, "moving {moving}");
        }
        assert_eq!(steadiest_gain(3, |_| 7.0), 3);
        // changes of 1 along alpha, 2 along beta, 3 along gamma, 4 along delta: alpha
        let got = steadiest_gain(3, |p| (p[0] + 2 * p[1] + 3 * p[2] + 4 * p[3]) as f64);
        assert_eq!(got, 0);
        // a single pick per gain has no neighbours: the grid's order
        assert_eq!(steadiest_gain(1, |p| p[0] as f64), 3);
    }
}
