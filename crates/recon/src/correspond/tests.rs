use rand::{Rng, SeedableRng};

use super::candidates::{from_total_order_bits, total_order_bits};
use super::refractive::{Adjacency, EpipolarGraph};
use super::*;

/// The integer keys put the candidates in the order of comparing (views, score, id):
/// ties in score included, and scores ordered as `total_cmp` orders them.
#[test]
fn candidate_order_is_views_then_score_then_id() {
    let specials = [0.0, -0.0, 1.0, -1.0, f64::INFINITY, f64::NEG_INFINITY, f64::NAN, 1e-300, -1e-300];
    for (a, b) in specials.iter().flat_map(|a| specials.iter().map(move |b| (*a, *b))) {
        assert_eq!(total_order_bits(a).cmp(&total_order_bits(b)), a.total_cmp(&b), "{a} vs {b}");
        assert_eq!(from_total_order_bits(total_order_bits(a)).to_bits(), a.to_bits());
    }
    // Three blocks of candidates whose views name them (their number, then the view's); in
    // the last one all of four views.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut blocks = vec![Candidates::default(), Candidates::default(), Candidates::default()];
    let mut all = Vec::new();
    for id in 0..5000 {
        let len = if id * 3 / 5000 == 2 { 4 } else { rng.random_range(2..6) };
        let score = f64::from(rng.random_range(0..50u8)) * 0.25;
        let views: Vec<(usize, usize)> = (0..len).map(|k| (id, k)).collect();
        blocks[id * 3 / 5000].push(&views, score, None);
        all.push((len, score, views));
    }
    // Stable: ties in views and score stay in the order found.
    all.sort_by(|p, q| q.0.cmp(&p.0).then(p.1.total_cmp(&q.1)));
    for parallel in [false, true] {
        let ordered = Candidates::in_order(&blocks, parallel);
        assert_eq!(ordered.items.len(), all.len());
        for (k, (len, score, views)) in all.iter().enumerate() {
            assert_eq!((ordered.items[k].1, ordered.items[k].2.to_bits()), (*len, score.to_bits()));
            assert_eq!(ordered.views(k), &views[..], "candidate {k}, parallel {parallel}");
        }
    }
}

/// With blobs the cliques rank as OpenPTV ranks them: a pair slightly further from its
/// epipolar line but of like images (its brightness, pixels and extent) comes before a
/// nearer one of unlike images; without, the nearer comes first.
#[test]
fn cliques_rank_by_their_images_likeness_with_blobs() {
    // Camera 0's centre 0 is the partner of camera 1's centres 0 (1 px off) and 1 (1.1 px).
    let adjacency = |starts: Vec<usize>, members: Vec<(usize, f64)>| Adjacency { starts, members };
    let graph = EpipolarGraph {
        counts: vec![1, 2],
        pairs: vec![
            vec![adjacency(vec![0, 0], vec![]), adjacency(vec![0, 2], vec![(0, 1.0), (1, 1.21)])],
            vec![adjacency(vec![0, 1, 2], vec![(0, 1.0), (0, 1.21)]), adjacency(vec![0, 0, 0], vec![])],
        ],
    };
    let used = vec![vec![false], vec![false, false]];
    let blob = |brightness: f64| Blob { pixels: 10.0, width: 3.0, height: 4.0, brightness };
    let blobs = vec![vec![blob(100.0)], vec![blob(10.0), blob(95.0)]];
    let first = |blobs: Option<&[Vec<Blob>]>| {
        let ordered = Candidates::in_order(
            &Matcher::cliques(&graph, &used, 2, blobs, super::refractive::ScoreRange::ALL, false, false),
            false,
        );
        assert_eq!(ordered.items.len(), 2);
        ordered.views(0).to_vec()
    };
    assert_eq!(first(None), vec![(0, 0), (1, 0)], "by distance: the nearer");
    assert_eq!(first(Some(&blobs)), vec![(0, 0), (1, 1)], "by OpenPTV's ranking: the like images");
    // OpenPTV's likeness: 4·(95/100) + 2 + 1 + 1, times 195.
    assert!((blob(100.0).likeness(&blob(95.0)) - (4.0 * 0.95 + 4.0) * 195.0).abs() < 1e-9);
}

/// Of two points nearer than any two markers the one of more views stays (then the lower
/// RMS); points 4 mm apart, and three in a row 2 mm apart of which the middle is the
/// strongest, keep what they should.
#[test]
fn points_nearer_than_any_two_markers_are_one() {
    let point = |x: f64, views: usize, rms_px: f64| Point {
        triangulated: Triangulated {
            position: Vec3::new(x, 1.0, 1.5),
            covariance: Matrix3::identity() * 1e-8,
            rms_px,
            worst_px: rms_px,
            views,
        },
        views: (0..views).map(|c| (c, 0)).collect(),
        prediction: None,
    };
    let kept = |points: Vec<Point>| {
        let mut points = points;
        drop_duplicates(&mut points);
        points.iter().map(|p| (p.triangulated.position.x, p.views.len())).collect::<Vec<_>>()
    };
    // The second point on a marker, 1 mm off, of fewer views (either order).
    assert_eq!(kept(vec![point(0.0, 12, 0.1), point(0.001, 5, 0.1)]), vec![(0.0, 12)]);
    assert_eq!(kept(vec![point(0.001, 5, 0.1), point(0.0, 12, 0.1)]), vec![(0.0, 12)]);
    // As many views: the lower RMS.
    assert_eq!(kept(vec![point(0.0, 6, 0.3), point(0.0005, 6, 0.1)]), vec![(0.0005, 6)]);
    // Two markers 4 mm apart.
    assert_eq!(kept(vec![point(0.0, 6, 0.1), point(0.004, 6, 0.1)]).len(), 2);
    // Three in a row 2 mm apart, the middle strongest: it alone stays.
    assert_eq!(kept(vec![point(-0.002, 5, 0.1), point(0.0, 9, 0.1), point(0.002, 5, 0.1)]), vec![(0.0, 9)]);
}

/// The grid finds what a scan of every centre finds: the nearest unused one (ties to the
/// larger index), and every unused one near a segment.
#[test]
fn grid_queries_equal_full_scans() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for round in 0..50 {
        let n = rng.random_range(0..300);
        let mut centres: Vec<Vector2<f64>> =
            (0..n).map(|_| Vector2::new(rng.random_range(-50.0..700.0), rng.random_range(0.0..500.0))).collect();
        if n > 3 {
            centres[1] = centres[0]; // a tie
            centres[2] = Vector2::new(f64::NAN, 1.0);
        }
        let used: Vec<bool> = (0..n).map(|_| rng.random_bool(0.2)).collect();
        let grid = Grid::new(&centres, [8.0, 40.0, 1e-3][round % 3]);
        for _ in 0..100 {
            let q = Vector2::new(rng.random_range(-100.0..800.0), rng.random_range(-100.0..600.0));
            let q = if n > 0 && rng.random_bool(0.2) { centres[0] } else { q };
            let gate = rng.random_range(0.5..60.0);
            assert_eq!(grid.nearest_unused(&used, &q, gate), nearest_unused(&centres, &used, &q, gate));
            let (dx, dy) = (rng.random_range(-200.0..200.0), rng.random_range(-200.0..200.0));
            // Oblique, level, upright, nearly level, and a point.
            let p2 = q + match rng.random_range(0..8) {
                0 => Vector2::new(dx, 0.0),
                1 => Vector2::new(0.0, dy),
                2 => Vector2::new(dx, 1e-13),
                3 => Vector2::zeros(),
                _ => Vector2::new(dx, dy),
            };
            let mut near = Vec::new();
            grid.near_segment(&q, &p2, gate, &used, &mut near);
            let mut near: Vec<usize> = near.into_iter().map(|(k, _)| k).collect();
            near.sort_unstable();
            let scan: Vec<usize> = (0..n)
                .filter(|&k| {
                    let (d, r) = (p2 - q, centres[k] - q);
                    // The segment's parameter as the grid computes it (by the reciprocal).
                    let inv = if d.norm_squared() > 0.0 { 1.0 / d.norm_squared() } else { 0.0 };
                    let t = (r.dot(&d) * inv).clamp(0.0, 1.0);
                    !used[k] && (r - d * t).norm_squared() <= gate * gate
                })
                .collect();
            assert_eq!(near, scan);
        }
    }
}

/// The nearest centre not yet used within `gate` px of `q` by a full scan (what
/// [`Grid::nearest_unused`] is tested against).
fn nearest_unused(centres: &[Vector2<f64>], used: &[bool], q: &Vector2<f64>, gate: f64) -> Option<usize> {
    let mut best = None;
    let mut best_d2 = gate * gate;
    for (k, p) in centres.iter().enumerate() {
        if used.get(k).copied().unwrap_or(true) {
            continue;
        }
        let d2 = (p - q).norm_squared();
        if d2 <= best_d2 {
            best_d2 = d2;
            best = Some(k);
        }
    }
    best
}

/// The chord shortcut of the epipolar curves is taken only where it makes the polyline the
/// subdivision makes: the curves of four cameras behind 8 mm of glass looking into water 12 cm
/// deep are chords for a 16 px band (test_cavity's) and not for a 0.5 px one; with either,
/// random rays of every pair give the same polyline both ways.
#[test]
fn epipolar_chords_are_taken_only_where_the_curve_is_straight() {
    let cameras = tank_cameras();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    for (tol, straight) in [(16.0, true), (0.5, false)] {
        let options = CorrespondOptions {
            epipolar_tol_px: tol,
            volume: Some([Vec3::new(-0.06, -0.06, -0.06), Vec3::new(0.06, 0.06, 0.06)]),
            ..CorrespondOptions::default()
        };
        let matcher = Matcher::new(&cameras, options);
        for a in 0..4 {
            for b in 0..4 {
                assert_eq!(matcher.straight_curves[a][b], straight && a < b, "tolerance {tol} px, cameras {a} → {b}");
                let (mut chord, mut subdivided) = (refractive::Curve::default(), refractive::Curve::default());
                for _ in 0..50 {
                    let pixel = Vector2::new(rng.random_range(0.0..1280.0), rng.random_range(0.0..1024.0));
                    let ray = View::new(&cameras, a, pixel).expect("undistorts").ray(&cameras[a]).expect("ray");
                    let shortcut = matcher.straight_curves[a][b];
                    let quick = matcher.epipolar_curve(&cameras[a], &ray, b, shortcut, None, &mut chord);
                    let full = matcher.epipolar_curve(&cameras[a], &ray, b, false, None, &mut subdivided);
                    assert_eq!(quick, full, "tolerance {tol} px, cameras {a} → {b}, pixel {pixel:?}");
                }
            }
        }
    }
}

/// Taking the candidates a part at a time, those that lost a centre dropped between parts,
/// takes what one pass over the whole ordered list takes: 20,000 candidates of two to four
/// views over 300 centres a camera, some of which the selection refuses (as it refuses an
/// inconsistent triangulation), in three blocks.
#[test]
fn taking_in_parts_takes_what_one_pass_takes() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut blocks = vec![Candidates::default(), Candidates::default(), Candidates::default()];
    for id in 0..20_000 {
        let len = rng.random_range(2..=4);
        let views: Vec<(usize, usize)> = (0..len).map(|c| (c, rng.random_range(0..300))).collect();
        blocks[id % 3].push(&views, f64::from(rng.random_range(0..5000u32)) * 0.01, None);
    }
    // Refused: those whose first centre's index is a multiple of 7.
    let take_from = |candidates: &Candidates, used: &mut Vec<Vec<bool>>, taken: &mut Vec<Vec<(usize, usize)>>| {
        for id in 0..candidates.items.len() {
            let views = candidates.views(id);
            if !views[0].1.is_multiple_of(7) && views.iter().all(|&(c, k)| !used[c][k]) {
                for &(c, k) in views {
                    used[c][k] = true;
                }
                taken.push(views.to_vec());
            }
        }
    };
    let (mut used, mut one_pass) = (vec![vec![false; 300]; 4], Vec::new());
    take_from(&Candidates::in_order(&blocks, false), &mut used, &mut one_pass);
    for parallel in [false, true] {
        let (mut used, mut in_parts, mut parts) = (vec![vec![false; 300]; 4], Vec::new(), 0);
        Candidates::take_in_order(&blocks, &mut used, parallel, |candidates, used| {
            parts += 1;
            take_from(candidates, used, &mut in_parts);
        });
        assert!(parts > 1, "taken in {parts} part(s)");
        assert_eq!(in_parts, one_pass, "parallel {parallel}");
    }
    assert!(one_pass.len() > 100, "{} taken", one_pass.len());
}

/// A volume unbounded along the rays bounds nothing: through windows it matches what no
/// volume matches (it matched nothing: every epipolar curve ran to infinity and was dropped).
#[test]
fn an_unbounded_volume_through_windows_is_no_volume() {
    let cameras = tank_cameras();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let particles = tank_particles(&mut rng, 40, 0.05);
    let centres = exact_images(&cameras, &particles);
    let found = |volume| {
        let options =
            CorrespondOptions { epipolar_tol_px: 1.0, reprojection_tol_px: 1.0, volume, ..Default::default() };
        Matcher::new(&cameras, options).frame(&centres, &[]).len()
    };
    let none = found(None);
    assert!(none >= 38, "{none} of 40 without a volume");
    assert_eq!(found(Some([Vec3::repeat(f64::NEG_INFINITY), Vec3::repeat(f64::INFINITY)])), none);
    let unbounded_in_depth = [Vec3::new(-0.06, -0.06, f64::NEG_INFINITY), Vec3::new(0.06, 0.06, f64::INFINITY)];
    assert!(found(Some(unbounded_in_depth)) >= 38);
}

/// `n` particles uniform in the tank's 0.1 m square, `depth` either side of z = 0.
fn tank_particles(rng: &mut impl Rng, n: usize, depth: f64) -> Vec<Vec3> {
    (0..n)
        .map(|_| {
            Vec3::new(rng.random_range(-0.05..0.05), rng.random_range(-0.05..0.05), rng.random_range(-depth..depth))
        })
        .collect()
}

/// Each camera's exact images of the particles, in the particles' order.
fn exact_images(cameras: &[Camera], particles: &[Vec3]) -> Vec<Vec<Vector2<f64>>> {
    cameras.iter().map(|c| particles.iter().map(|x| c.project(x).expect("visible")).collect()).collect()
}

/// Four cameras 0.7 m from the origin behind 8 mm of glass (z = −0.1 m), looking into water.
fn tank_cameras() -> Vec<Camera> {
    use primas_calib::{Exterior, Interior, Window};
    let window = Window {
        normal: [0.0, 0.0, -1.0],
        distance: 0.1,
        thickness: 0.008,
        n_camera: 1.0,
        n_window: 1.49,
        n_object: 1.33,
    };
    [(-0.35, -0.2), (0.35, -0.2), (-0.35, 0.2), (0.35, 0.2)]
        .iter()
        .enumerate()
        .map(|(i, &(x, y))| {
            let exterior =
                Exterior::look_at(Vec3::new(x, y, -0.7), Vec3::zeros(), Vec3::new(0.0, -1.0, 0.0)).expect("look at");
            let mut c =
                Camera::new(format!("cam{i}"), 1280, 1024, Interior::pinhole(2500.0, 2500.0, 640.0, 512.0), exterior);
            c.window = Some(window);
            c
        })
        .collect()
}

/// Tolerances are refused by name when they are not positive or wider than every image
/// (where a frame's search would form every combination of its centres).
#[test]
fn tolerances_wider_than_the_images_are_refused() {
    let cameras = tank_cameras();
    let with = |epipolar_tol_px: f64, reprojection_tol_px: f64| {
        CorrespondOptions { epipolar_tol_px, reprojection_tol_px, ..Default::default() }.validate(&cameras)
    };
    assert_eq!(with(16.7, 12.0), Ok(()));
    let e = with(1e6, 12.0).unwrap_err();
    assert!(e.contains("epipolar_tol_px") && e.contains("1639 px"), "{e}");
    assert!(with(16.7, f64::NAN).unwrap_err().contains("reprojection_tol_px"));
    assert!(with(0.0, 1.0).unwrap_err().contains("positive"));
    // Without image sizes only the sign is checked.
    let no_size: Vec<Camera> = cameras.iter().cloned().map(|c| Camera { width: 0, height: 0, ..c }).collect();
    assert_eq!(CorrespondOptions { epipolar_tol_px: 1e6, ..Default::default() }.validate(&no_size), Ok(()));
}

/// A camera does not see a point beyond its lens's reach: 70° off the axis of a barrel lens
/// (k1 −0.12, folding at 59°) `project` puts the point a quarter of the way to the image's
/// edge, and a centre lying there is neither claimed for the point's prediction nor made a
/// view of it by the search without one; the three cameras that see it make it alone.
#[test]
fn a_lens_does_not_see_beyond_its_reach() {
    use primas_calib::{Distortion, Exterior, Interior};
    let point = Vec3::new(0.1, 0.05, 0.2);
    let mut cameras: Vec<Camera> = [Vec3::new(3.0, 0.0, 0.5), Vec3::new(0.0, 3.0, 0.5), Vec3::new(-3.0, 0.2, 0.5)]
        .iter()
        .enumerate()
        .map(|(k, c)| {
            let exterior = Exterior::look_at(*c, Vec3::zeros(), Vec3::z()).expect("a view");
            Camera::new(format!("c{k}"), 1280, 1024, Interior::pinhole(1000.0, 1000.0, 640.0, 512.0), exterior)
        })
        .collect();
    let centre = Vec3::new(0.0, -2.0, 0.2);
    let to_point = (point - centre).normalize();
    let axis = nalgebra::Rotation3::from_axis_angle(&Vec3::z_axis(), -70f64.to_radians()) * to_point;
    let mut barrel = Interior::pinhole(1000.0, 1000.0, 640.0, 512.0);
    barrel.distortion = Distortion { k1: -0.12, ..Distortion::default() };
    let exterior = Exterior::look_at(centre, centre + axis, Vec3::z()).expect("a view");
    cameras.push(Camera::new("barrel", 1280, 1024, barrel, exterior));
    let folded = cameras[3].project(&point).expect("in front of it");
    assert!(cameras[3].contains(&folded), "{folded:?}");
    assert_eq!(cameras[3].project_within(&point, cameras[3].interior.distortion.reach()), None);
    let centres: Vec<Vec<Vector2<f64>>> = cameras.iter().map(|c| vec![c.project(&point).expect("in front")]).collect();
    let matcher =
        Matcher::new(&cameras, CorrespondOptions { reprojection_tol_px: 2.0, ..CorrespondOptions::default() });
    for predictions in [vec![Prediction { position: point, gate: 0.01 }], Vec::new()] {
        let points = matcher.frame(&centres, &predictions);
        assert_eq!(points.len(), 1, "{points:?}");
        let mut views = points[0].views.clone();
        views.sort_unstable();
        assert_eq!(views, vec![(0, 0), (1, 0), (2, 0)], "with {} predictions", predictions.len());
        assert!((points[0].triangulated.position - point).norm() < 1e-9);
    }
}

/// Through windows the cliques are formed in rounds of their scores, the low ones taken
/// first: the same points as one round over every score, wherever the rounds split, in a
/// dense tank frame with noise, lost views and stray centres (ghost cliques by the hundred),
/// and in a sparse one of two cameras (pairs).
#[test]
fn cliques_formed_in_rounds_of_score_are_the_same_points() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
    for (n_cams, n_particles) in [(4, 600), (2, 60)] {
        let cameras = &tank_cameras()[..n_cams];
        let particles = tank_particles(&mut rng, n_particles, 0.03);
        let mut centres: Vec<Vec<Vector2<f64>>> = vec![Vec::new(); n_cams];
        for (c, seen) in cameras.iter().zip(&mut centres) {
            for x in &particles {
                if rng.random_bool(0.9) {
                    let noise = Vector2::new(rng.random_range(-0.4..0.4), rng.random_range(-0.4..0.4));
                    seen.push(c.project(x).expect("visible") + noise);
                }
            }
            seen.extend(
                (0..n_particles / 20)
                    .map(|_| Vector2::new(rng.random_range(0.0..1280.0), rng.random_range(0.0..1024.0))),
            );
        }
        let options = CorrespondOptions {
            epipolar_tol_px: 3.0,
            reprojection_tol_px: 2.0,
            volume: Some([Vec3::repeat(-0.06), Vec3::repeat(0.06)]),
            ..Default::default()
        };
        let points = |first_round: Option<f64>, threads: usize| {
            let mut matcher = Matcher::new(cameras, CorrespondOptions { threads, ..options });
            matcher.first_round = first_round;
            let points = matcher.frame(&centres, &[]);
            points.iter().map(|p| (p.views.clone(), p.triangulated.position.map(f64::to_bits))).collect::<Vec<_>>()
        };
        let one_round = points(None, 1);
        let of = |n: usize| one_round.iter().filter(|(v, _)| v.len() == n).count();
        let found = (of(4), of(3), of(2));
        if n_cams == 4 {
            assert!(found.0 > 300 && found.1 > 50, "of four, three, two: {found:?}");
        } else {
            assert!(found.2 > 10, "pairs: {found:?}");
        }
        for (fraction, threads) in [(0.05, 1), (0.25, 1), (0.25, 2), (0.6, 1)] {
            assert!(
                points(Some(fraction), threads) == one_round,
                "{n_cams} cameras: split at {fraction} of the tolerance, {threads} threads"
            );
        }
    }
}

/// The pairs formed for the selection are exactly the unambiguous ones of all the pairs (it
/// takes no other): in a dense tank frame of three cameras, where most pairs are ambiguous.
#[test]
fn only_unambiguous_pairs_are_formed_and_all_of_them() {
    let cameras = &tank_cameras()[..3];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let particles = tank_particles(&mut rng, 300, 0.03);
    let centres = exact_images(cameras, &particles);
    let options = CorrespondOptions {
        epipolar_tol_px: 3.0,
        volume: Some([Vec3::repeat(-0.06), Vec3::repeat(0.06)]),
        ..Default::default()
    };
    let matcher = Matcher::new(cameras, options);
    let used: Vec<Vec<bool>> = centres.iter().map(|c| vec![false; c.len()]).collect();
    let grids: Vec<Grid> = centres.iter().map(|c| Grid::new(c, 8.0)).collect();
    let rays: Vec<Vec<Option<(Vec3, Vec3)>>> = (0..3)
        .map(|c| centres[c].iter().map(|p| View::new(cameras, c, *p).ok().and_then(|v| v.ray(&cameras[c]))).collect())
        .collect();
    let graph = matcher.epipolar_graph(&used, &grids, &rays, false);
    let pairs = |unambiguous: bool| {
        let blocks = Matcher::cliques(&graph, &used, 2, None, ScoreRange::ALL, unambiguous, false);
        let ordered = Candidates::in_order(&blocks, false);
        (0..ordered.items.len()).map(|k| (ordered.views(k).to_vec(), ordered.items[k].2.to_bits())).collect::<Vec<_>>()
    };
    let all = pairs(false);
    let sole = |(a, i): (usize, usize), b: usize| graph.partners(a, i, b).len() <= 1;
    let unambiguous: Vec<_> = all.iter().filter(|(v, _)| sole(v[0], v[1].0) && sole(v[1], v[0].0)).cloned().collect();
    assert!(
        all.len() > 4 * unambiguous.len() && !unambiguous.is_empty(),
        "{} pairs, {} unambiguous",
        all.len(),
        unambiguous.len()
    );
    assert_eq!(pairs(true), unambiguous);
}

/// Each camera's tables of the observed volume's faces stand for its exact projection to
/// within their tolerance anywhere they answer (not only at the cells' centres they are
/// checked at), through the tank's glass with barrel distortion, for a depth slab (two faces)
/// and a closed box (six): and they answer for nearly all of the face the rays meet.
#[test]
fn face_tables_stand_for_the_projection() {
    use super::faces::{Face, TABLE_TOL_PX};
    use primas_calib::Distortion;
    let mut cameras = tank_cameras();
    for (c, k1) in cameras.iter_mut().zip([-0.12, 0.0, 0.08, -0.05]) {
        c.interior.distortion = Distortion { k1, ..Distortion::default() };
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let slab = [Vec3::new(f64::NEG_INFINITY, f64::NEG_INFINITY, -0.03), Vec3::new(f64::INFINITY, f64::INFINITY, 0.03)];
    let closed = [Vec3::new(-0.06, -0.05, -0.03), Vec3::new(0.06, 0.05, 0.03)];
    for (volume, faces) in [(slab, 2), (closed, 6)] {
        let matcher = Matcher::new(&cameras, CorrespondOptions { volume: Some(volume), ..Default::default() });
        let tables = matcher.face_tables(usize::MAX).expect("a bounded volume has tables");
        let (mut answered, mut asked, mut worst) = (0, 0, 0.0_f64);
        for (b, camera) in cameras.iter().enumerate().skip(1) {
            let made = tables[b].iter().filter(|t| t.is_some()).count();
            assert_eq!(made, faces, "camera {b}");
            for axis in 0..3 {
                for upper in [false, true] {
                    let Some(table) = &tables[b][Face { axis, upper }.index()] else { continue };
                    for _ in 0..400 {
                        let mut x = Vec3::new(rng.random_range(-0.06..0.06), rng.random_range(-0.05..0.05), 0.0);
                        x.z = rng.random_range(-0.03..0.03);
                        x[axis] = if upper { volume[1][axis] } else { volume[0][axis] };
                        let exact = camera.project_within(&x, camera.interior.distortion.reach());
                        let seen = |c: &Camera| c.project(&x).is_some_and(|p| c.contains(&p));
                        let wanted = seen(camera) && seen(&cameras[0]);
                        asked += usize::from(wanted);
                        if let Some(p) = table.project(&x) {
                            answered += usize::from(wanted);
                            let exact = exact.expect("a table answers only where the camera sees");
                            worst = worst.max((p - exact).norm());
                        }
                    }
                }
            }
        }
        assert!(worst <= TABLE_TOL_PX, "{faces} faces: {worst:e} px");
        assert!(answered * 10 >= asked * 8, "{faces} faces: answered {answered} of {asked}");
    }
    let unbounded = Matcher::new(&cameras, CorrespondOptions::default());
    assert!(unbounded.face_tables(usize::MAX).is_none());
}

/// A frame's points through windows are the same, views and positions bit for bit, with the
/// curves' ends from the face tables and projected one by one: in a dense tank frame with
/// noise, lost views and stray centres. A frame too small to pay for the tables does not make
/// them; a matcher of the same rig takes those made before.
#[test]
fn face_tables_give_the_same_points() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
    let cameras = tank_cameras();
    let particles = tank_particles(&mut rng, 1500, 0.03);
    let centres: Vec<Vec<Vector2<f64>>> = exact_images(&cameras, &particles)
        .into_iter()
        .map(|seen| {
            let mut kept = Vec::new();
            for p in seen {
                if rng.random_bool(0.9) {
                    kept.push(p + Vector2::new(rng.random_range(-0.4..0.4), rng.random_range(-0.4..0.4)));
                }
            }
            let mut seen = kept;
            seen.extend((0..50).map(|_| Vector2::new(rng.random_range(0.0..1280.0), rng.random_range(0.0..1024.0))));
            seen
        })
        .collect();
    let options = CorrespondOptions {
        epipolar_tol_px: 3.0,
        reprojection_tol_px: 2.0,
        volume: Some([Vec3::new(-0.06, -0.06, -0.03), Vec3::new(0.06, 0.06, 0.03)]),
        ..Default::default()
    };
    let points = |tables: bool| {
        let mut matcher = Matcher::new(&cameras, options);
        matcher.use_face_tables = tables;
        let small: Vec<Vec<Vector2<f64>>> = centres.iter().map(|c| c[..20].to_vec()).collect();
        matcher.frame(&small, &[]);
        assert!(matcher.face_tables.get().is_none(), "a frame of 20 centres a camera made the tables");
        let points = matcher.frame(&centres, &[]);
        assert_eq!(matcher.face_tables.get().is_some(), tables);
        points.iter().map(|p| (p.views.clone(), p.triangulated.position.map(f64::to_bits))).collect::<Vec<_>>()
    };
    let exact = points(false);
    assert!(exact.iter().filter(|(v, _)| v.len() == 4).count() > 900, "{} points", exact.len());
    assert!(points(true) == exact);
    // Another matcher of the same cameras and volume takes the tables made before.
    let [first, second] = [0, 1].map(|_| {
        let matcher = Matcher::new(&cameras, options);
        matcher.frame(&centres, &[]);
        std::sync::Arc::clone(matcher.face_tables.get().expect("made"))
    });
    assert!(std::sync::Arc::ptr_eq(&first, &second));
}

/// A camera without an image size (a file that gave none) makes no tables of its own: the
/// frame's points are those without tables, with no panic.
#[test]
fn face_tables_without_an_image_size() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let mut cameras = tank_cameras();
    let particles = tank_particles(&mut rng, 1200, 0.03);
    let centres = exact_images(&cameras, &particles);
    (cameras[1].width, cameras[1].height) = (0, 0);
    let options = CorrespondOptions {
        epipolar_tol_px: 2.0,
        reprojection_tol_px: 1.0,
        // A depth slab, as OpenPTV's volumes are.
        volume: Some([
            Vec3::new(f64::NEG_INFINITY, f64::NEG_INFINITY, -0.03),
            Vec3::new(f64::INFINITY, f64::INFINITY, 0.03),
        ]),
        ..Default::default()
    };
    let points = |tables: bool| {
        let mut matcher = Matcher::new(&cameras, options);
        matcher.use_face_tables = tables;
        let points = matcher.frame(&centres, &[]);
        if tables {
            let made = matcher.face_tables.get().expect("a frame this large makes them");
            assert!(made[1].iter().all(Option::is_none), "the camera without a size has tables");
            assert!(made[2].iter().any(Option::is_some));
        }
        points
            .iter()
            .map(|p| (p.views.clone(), p.triangulated.position.map(f64::to_bits).into()))
            .collect::<Vec<(_, [u64; 3])>>()
    };
    let exact = points(false);
    assert!(exact.iter().filter(|(v, _)| v.len() == 4).count() > 1000, "{} points", exact.len());
    // Exact images score their particles' cliques ~1e-10 px: the tables' 1e-6 px may order
    // those ties otherwise, so the points are compared as sets.
    let (mut exact, mut with) = (exact, points(true));
    exact.sort_unstable();
    with.sort_unstable();
    assert!(with == exact);
}
