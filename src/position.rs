//! Ground truth from positions: each frame's position interpolated at its time, and a query
//! frame's correct references are the reference frames within a radius of it. Plain data, no I/O
//! (the fixes are read by [`crate::input::positions`]).
//!
//! - Interpolation ([`interpolate`]): linear in time between the two fixes around the frame's
//!   time; a frame before the first fix, after the last, or between two fixes more than
//!   [`MAX_GAP_NS`] apart has no position. Latitude and longitude are interpolated as numbers
//!   (the longitude difference taken the short way round the antimeridian): over a gap of at
//!   most 5 s at vehicle speeds (under ~200 m) this differs from the great-circle interpolation
//!   by far less than a GNSS fix's own error.
//! - Distance ([`distance`]): [`Space::Geodetic`] (latitude, longitude in degrees) by the
//!   haversine formula on a sphere of the IUGG mean Earth radius [`EARTH_RADIUS_M`] (R. W.
//!   Sinnott, "Virtues of the Haversine", Sky and Telescope 68(2), 1984):
//!   `d = 2 R asin(sqrt(sin^2(dphi/2) + cos phi1 cos phi2 sin^2(dlambda/2)))`; altitude is not
//!   used (GNSS altitude is several times noisier than the horizontal fix, and a place is
//!   where it is on the map). Haversine rather than a local tangent plane: it needs no origin,
//!   holds over any extent (a 700 km Nordland line included) and is well conditioned for small
//!   distances; its spherical model is off the WGS84 ellipsoid by at most ~0.5%, i.e. 5 cm at a
//!   10 m radius. [`Space::Cartesian`] (x, y, z in metres, one map frame) is Euclidean.
//! - The radius search ([`within_radius`]) sorts the reference frames by their first coordinate
//!   (latitude, or x) and checks only those in the band that can be within the radius (for the
//!   haversine `d >= R |dphi|`), in parallel over query frames; [`within_radius_naive`] checks
//!   every pair and is its twin in the tests.

use rayon::prelude::*;

/// Mean Earth radius (IUGG, R1 = (2a + b) / 3 of WGS84), in metres.
pub const EARTH_RADIUS_M: f64 = 6_371_008.8;

/// The longest gap between two fixes a frame's position is interpolated across (5 s); a frame
/// in a longer gap has no position, hence no ground truth.
pub const MAX_GAP_NS: u64 = 5_000_000_000;

/// What the three coordinates of a position are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Space {
    /// Latitude and longitude in degrees, altitude in metres (WGS84 as GNSS reports it).
    Geodetic,
    /// x, y, z in metres in one map frame.
    Cartesian,
}

/// One position sample: its time (ns) and its coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fix {
    /// When the position was measured (ns).
    pub time: u64,
    /// Latitude, longitude (degrees), altitude (m); or x, y, z (m).
    pub position: [f64; 3],
}

/// The position at each of `times`, interpolated linearly between the fixes around it (`fixes`
/// sorted by time; of fixes with equal times the last is used at that time). `None`: before
/// the first fix, after the last, or in a gap longer than `max_gap` ns.
pub fn interpolate(space: Space, fixes: &[Fix], times: &[u64], max_gap: u64) -> Vec<Option<[f64; 3]>> {
    debug_assert!(fixes.windows(2).all(|w| w[0].time <= w[1].time), "fixes sorted by time");
    times
        .iter()
        .map(|&t| {
            let j = fixes.partition_point(|f| f.time <= t);
            let a = fixes.get(j.checked_sub(1)?)?;
            if a.time == t {
                return Some(a.position);
            }
            let b = fixes.get(j)?;
            let gap = b.time - a.time;
            if gap > max_gap {
                return None;
            }
            let w = (t - a.time) as f64 / gap as f64;
            let mut delta: [f64; 3] = std::array::from_fn(|k| b.position[k] - a.position[k]);
            if space == Space::Geodetic {
                // The short way round: a longitude difference in (-180, 180].
                if delta[1] > 180.0 {
                    delta[1] -= 360.0;
                } else if delta[1] <= -180.0 {
                    delta[1] += 360.0;
                }
            }
            let mut p: [f64; 3] = std::array::from_fn(|k| a.position[k] + w * delta[k]);
            if space == Space::Geodetic {
                if p[1] > 180.0 {
                    p[1] -= 360.0;
                } else if p[1] <= -180.0 {
                    p[1] += 360.0;
                }
            }
            Some(p)
        })
        .collect()
}

/// The distance in metres between two positions of `space` (haversine, or Euclidean).
pub fn distance(space: Space, a: &[f64; 3], b: &[f64; 3]) -> f64 {
    match space {
        Space::Geodetic => {
            let (phi1, phi2) = (a[0].to_radians(), b[0].to_radians());
            let dphi = phi2 - phi1;
            let dlambda = (b[1] - a[1]).to_radians();
            let h = (dphi / 2.0).sin().powi(2) + phi1.cos() * phi2.cos() * (dlambda / 2.0).sin().powi(2);
            2.0 * EARTH_RADIUS_M * h.min(1.0).sqrt().asin()
        }
        Space::Cartesian => {
            let d: f64 = (0..3).map(|k| (a[k] - b[k]).powi(2)).sum();
            d.sqrt()
        }
    }
}

/// How far the first coordinate may differ between two positions within `radius` metres (the
/// band [`within_radius`] searches), with a margin for rounding.
fn band(space: Space, radius: f64) -> f64 {
    let h = match space {
        // d >= R |dphi| (the haversine term is at least sin^2(dphi/2)).
        Space::Geodetic => (radius / EARTH_RADIUS_M).to_degrees(),
        Space::Cartesian => radius,
    };
    h * (1.0 + 1e-9) + 1e-12
}

/// For each query position, the reference frames (ascending) whose positions are within
/// `radius` metres (`<=`); a frame without a position has none and is no one's.
pub fn within_radius(
    space: Space,
    query: &[Option<[f64; 3]>],
    reference: &[Option<[f64; 3]>],
    radius: f64,
) -> Vec<Vec<usize>> {
    let mut sorted: Vec<(f64, usize)> =
        reference.iter().enumerate().filter_map(|(i, p)| p.map(|p| (p[0], i))).collect();
    sorted.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let h = band(space, radius);
    query
        .par_iter()
        .map(|q| {
            let Some(q) = q else { return Vec::new() };
            let lo = sorted.partition_point(|&(k, _)| k < q[0] - h);
            let mut hits: Vec<usize> = sorted[lo..]
                .iter()
                .take_while(|&&(k, _)| k <= q[0] + h)
                .filter(|&&(_, i)| reference[i].is_some_and(|r| distance(space, q, &r) <= radius))
                .map(|&(_, i)| i)
                .collect();
            hits.sort_unstable();
            hits
        })
        .collect()
}

/// [`within_radius`] by checking every pair: its twin in the tests.
pub fn within_radius_naive(
    space: Space,
    query: &[Option<[f64; 3]>],
    reference: &[Option<[f64; 3]>],
    radius: f64,
) -> Vec<Vec<usize>> {
    query
        .iter()
        .map(|q| match q {
            None => Vec::new(),
            Some(q) => (0..reference.len())
                .filter(|&i| reference[i].is_some_and(|r| distance(space, q, &r) <= radius))
                .collect(),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fix(t: u64, x: f64, y: f64) -> Fix {
        Fix { time: t, position: [x, y, 0.0] }
    }

    #[test]
    fn interpolation_by_hand() {
        let fixes =
            [fix(10, 0.0, 0.0), fix(20, 10.0, -4.0), fix(20, 12.0, -4.0), fix(40, 16.0, 0.0), fix(100, 0.0, 0.0)];
        let got = interpolate(Space::Cartesian, &fixes, &[5, 10, 15, 20, 30, 40, 41, 100, 101], 50);
        assert_eq!(
            got,
            vec![
                None,                  // before the first fix
                Some([0.0, 0.0, 0.0]), // at the first fix
                Some([5.0, -2.0, 0.0]),
                Some([12.0, -4.0, 0.0]), // equal times: the last
                Some([14.0, -2.0, 0.0]), // halfway from (12, -4) to (16, 0)
                Some([16.0, 0.0, 0.0]),
                None,                  // a gap of 60 > 50
                Some([0.0, 0.0, 0.0]), // at the last fix
                None,                  // after the last
            ]
        );
        assert_eq!(interpolate(Space::Cartesian, &[], &[0, 1], 50), vec![None, None]);
        assert_eq!(interpolate(Space::Cartesian, &fixes, &[41], 60), vec![Some([16.0 - 16.0 / 60.0, 0.0, 0.0])]);
    }

    #[test]
    fn longitude_is_interpolated_across_the_antimeridian() {
        let fixes = [fix(0, 10.0, 179.0), fix(4, 12.0, -179.0)];
        let got = interpolate(Space::Geodetic, &fixes, &[1, 2, 3], 10);
        assert_eq!(got, vec![Some([10.5, 179.5, 0.0]), Some([11.0, 180.0, 0.0]), Some([11.5, -179.5, 0.0])]);
    }

    #[test]
    fn haversine_by_hand() {
        // One degree of latitude is R * pi / 180 along a meridian.
        let d = distance(Space::Geodetic, &[10.0, 20.0, 0.0], &[11.0, 20.0, 500.0]);
        assert!((d - EARTH_RADIUS_M * std::f64::consts::PI / 180.0).abs() < 1e-6, "{d}");
        // A quarter of the equator.
        let d = distance(Space::Geodetic, &[0.0, 0.0, 0.0], &[0.0, 90.0, 0.0]);
        assert!((d - EARTH_RADIUS_M * std::f64::consts::FRAC_PI_2).abs() < 1e-6, "{d}");
        // Across the antimeridian: 2 degrees of longitude at 60 degrees north is about
        // 2 * (pi / 180) * R * cos 60 (the great circle is slightly shorter than the parallel).
        let d = distance(Space::Geodetic, &[60.0, 179.0, 0.0], &[60.0, -179.0, 0.0]);
        let parallel = 2.0f64.to_radians() * EARTH_RADIUS_M * 0.5;
        assert!(d < parallel && d > parallel * 0.9999, "{d} {parallel}");
        assert_eq!(distance(Space::Cartesian, &[1.0, 2.0, 3.0], &[4.0, 6.0, 3.0]), 5.0);
    }

    #[test]
    fn the_band_search_equals_every_pair() {
        let mut s = crate::rng::SplitMix64::new(7);
        for (space, scale, radius) in
            [(Space::Cartesian, 100.0, 7.5), (Space::Geodetic, 0.001, 9.0), (Space::Geodetic, 0.0005, 0.0)]
        {
            let point = |s: &mut crate::rng::SplitMix64| {
                (s.next_f64() < 0.9).then(|| [63.0 + scale * s.next_f64(), 10.0 + scale * s.next_f64(), s.next_f64()])
            };
            let q: Vec<_> = (0..300).map(|_| point(&mut s)).collect();
            let mut r: Vec<_> = (0..400).map(|_| point(&mut s)).collect();
            // Exact duplicates and a point exactly on the radius.
            r[5] = q[3];
            let fast = within_radius(space, &q, &r, radius);
            assert_eq!(fast, within_radius_naive(space, &q, &r, radius), "{space:?}");
            assert!(fast.iter().map(Vec::len).sum::<usize>() > 0);
        }
        let on = [Some([3.0, 4.0, 0.0])];
        assert_eq!(within_radius(Space::Cartesian, &[Some([0.0; 3])], &on, 5.0), vec![vec![0]]);
        assert_eq!(within_radius(Space::Cartesian, &[Some([0.0; 3])], &on, 4.999), vec![Vec::<usize>::new()]);
    }

    /// A Nordland-size case: 3576 x 3576 frames along a 730 km line north with GNSS noise,
    /// radius 25 m; the band search against every pair, and both timed.
    #[test]
    fn a_nordland_size_case() {
        let mut s = crate::rng::SplitMix64::new(3);
        let n = 3576;
        let pts = |s: &mut crate::rng::SplitMix64| -> Vec<Option<[f64; 3]>> {
            (0..n)
                .map(|k| {
                    let along = k as f64 * 204.0 + 3.0 * s.next_f64();
                    Some([63.4 + (along / EARTH_RADIUS_M).to_degrees(), 10.4 + 1e-5 * s.next_f64(), 0.0])
                })
                .collect()
        };
        let (q, r) = (pts(&mut s), pts(&mut s));
        let clock = std::time::Instant::now();
        let fast = within_radius(Space::Geodetic, &q, &r, 25.0);
        let t_fast = clock.elapsed();
        let clock = std::time::Instant::now();
        let naive = within_radius_naive(Space::Geodetic, &q, &r, 25.0);
        let t_naive = clock.elapsed();
        assert_eq!(fast, naive);
        assert!(fast.iter().all(|c| c.len() <= 2) && fast.iter().filter(|c| !c.is_empty()).count() > n / 2);
        eprintln!("3576 x 3576 radius search: band {t_fast:.2?}, every pair {t_naive:.2?}");
    }
}
