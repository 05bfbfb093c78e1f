use std::vec;
use std::vec::Vec;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::blob::MAX_SIDE;

/// A marker found by plain flood fill, with exact sums and float centres.
#[derive(Debug, Clone)]
struct Reference {
    area: u64,
    min_x: usize,
    min_y: usize,
    max_x: usize,
    max_y: usize,
    /// Paper eq. 1 literally: x = Σ (x_i − ½dx_i)·dx_i / Σdx_i with x_i the trailing edge
    /// (pixel k spanning [k, k+1)); minus ½ for OpenCV's pixel centres.
    x: f64,
    y: f64,
    grey_x: f64,
    grey_y: f64,
    weight: u64,
    mu20: f64,
    mu02: f64,
    mu11: f64,
    /// The marker's pixels (indices into the image).
    pixels: Vec<usize>,
}

fn flood_fill(img: &[u8], w: usize, h: usize, t: u8, conn: Connectivity) -> Vec<Reference> {
    let mut seen = vec![false; w * h];
    let mut out = Vec::new();
    for start in 0..w * h {
        if seen[start] || img[start] < t {
            continue;
        }
        let mut stack = vec![start];
        seen[start] = true;
        let mut px = Vec::new();
        while let Some(i) = stack.pop() {
            px.push(i);
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    if (dx == 0 && dy == 0) || (conn == Connectivity::Four && dx != 0 && dy != 0) {
                        continue;
                    }
                    let (nx, ny) = (x + dx, y + dy);
                    if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                        continue;
                    }
                    let j = ny as usize * w + nx as usize;
                    if !seen[j] && img[j] >= t {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        let area = px.len() as u64;
        let (mut sx, mut sy, mut sw, mut swx, mut swy, mut sxx, mut syy, mut sxy) =
            (0.0, 0.0, 0u64, 0.0, 0.0, 0.0, 0.0, 0.0);
        let (mut min_x, mut min_y, mut max_x, mut max_y) = (usize::MAX, usize::MAX, 0, 0);
        for &i in &px {
            let (x, y) = (i % w, i / w);
            let g = u64::from(img[i] - t);
            sx += x as f64;
            sy += y as f64;
            sxx += (x * x) as f64;
            syy += (y * y) as f64;
            sxy += (x * y) as f64;
            sw += g;
            swx += (g * x as u64) as f64;
            swy += (g * y as u64) as f64;
            min_x = min_x.min(x);
            min_y = min_y.min(y);
            max_x = max_x.max(x);
            max_y = max_y.max(y);
        }
        let a = area as f64;
        // The paper's formula, from runs: Σ (trailing − ½·dx)·dx / Σ dx with trailing = end.
        let mut paper_num = 0.0;
        for y in min_y..=max_y {
            let mut x = 0;
            while x < w {
                if px.contains(&(y * w + x)) {
                    let s = x;
                    while x < w && px.contains(&(y * w + x)) {
                        x += 1;
                    }
                    let dx = (x - s) as f64;
                    paper_num += (x as f64 - 0.5 * dx) * dx;
                } else {
                    x += 1;
                }
            }
        }
        let (cx, cy) = (sx / a, sy / a);
        out.push(Reference {
            area,
            min_x,
            min_y,
            max_x,
            max_y,
            x: paper_num / a - 0.5,
            y: sy / a,
            grey_x: if sw > 0 { swx / sw as f64 } else { paper_num / a - 0.5 },
            grey_y: if sw > 0 { swy / sw as f64 } else { sy / a },
            weight: sw,
            mu20: sxx / a - cx * cx,
            mu02: syy / a - cy * cy,
            mu11: sxy / a - cx * cy,
            pixels: px,
        });
    }
    out
}

/// Runs the firmware's merging over edge events (in its own frame: the processor and the
/// marker list are large for a test thread's stack).
fn detect_events(events: &[EdgeEvent], config: Config) -> (Vec<Marker>, u8) {
    let mut p = std::boxed::Box::new(FrameProcessor::<64, 1024>::new(config));
    let mut out = std::boxed::Box::<MarkerList<4096>>::default();
    for e in events {
        p.push_edge(e, &mut *out);
    }
    let flags = p.finish_frame(&mut *out);
    (out.as_slice().to_vec(), flags)
}

/// Runs the firmware pipeline over an 8-bit image.
fn detect<const R: usize, const O: usize, const M: usize>(
    img: &[u8],
    w: usize,
    h: usize,
    config: Config,
) -> (Vec<Marker>, u8) {
    let mut p = FrameProcessor::<R, O>::new(config);
    let mut out = MarkerList::<M>::default();
    for row in img.chunks(w).take(h) {
        p.push_line_u8(row, &mut out);
    }
    let flags = p.finish_frame(&mut out);
    (out.as_slice().to_vec(), flags)
}

fn key_m(m: &Marker) -> (u16, u16, u32) {
    (m.min_y, m.min_x, m.area)
}

fn key_r(r: &Reference) -> (u16, u16, u32) {
    (r.min_y as u16, r.min_x as u16, r.area as u32)
}

/// Draws a random test image: discs, rectangles, single pixels, noise, and hand-made U, W and
/// spiral shapes, some touching the border.
fn random_image(rng: &mut ChaCha8Rng, w: usize, h: usize) -> Vec<u8> {
    let mut img = vec![0u8; w * h];
    let set = |img: &mut Vec<u8>, x: i64, y: i64, g: u8| {
        if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
            let i = y as usize * w + x as usize;
            img[i] = img[i].max(g);
        }
    };
    for _ in 0..rng.random_range(0..12) {
        let (cx, cy) = (rng.random_range(-3.0..w as f64 + 3.0), rng.random_range(-3.0..h as f64 + 3.0));
        let r: f64 = rng.random_range(0.3..6.0);
        for y in (cy - r - 1.0) as i64..=(cy + r + 1.0) as i64 {
            for x in (cx - r - 1.0) as i64..=(cx + r + 1.0) as i64 {
                let d = ((x as f64 - cx).powi(2) + (y as f64 - cy).powi(2)).sqrt();
                if d <= r {
                    let g = (255.0 * (1.0 - 0.7 * d / r)) as u8;
                    set(&mut img, x, y, g);
                }
            }
        }
    }
    match rng.random_range(0..6) {
        0 => {
            // U and W shapes open at the top: the arms merge only at the bottom.
            let (x0, y0) = (rng.random_range(0..w as i64 - 10), rng.random_range(0..h as i64 - 8));
            for y in 0..8 {
                for arm in [0, 4, 8] {
                    set(&mut img, x0 + arm, y0 + y, 200);
                }
            }
            for x in 0..=8 {
                set(&mut img, x0 + x, y0 + 7, 200);
            }
        }
        1 => {
            // A square spiral, arms one pixel apart.
            let (mut x, mut y) = (rng.random_range(10..w as i64 - 10), rng.random_range(10..h as i64 - 10));
            let dirs = [(1, 0), (0, 1), (-1, 0), (0, -1)];
            let mut len = 1;
            for k in 0..14 {
                let (dx, dy) = dirs[k % 4];
                for _ in 0..len {
                    set(&mut img, x, y, 180);
                    x += dx;
                    y += dy;
                }
                if k % 2 == 1 {
                    len += 2;
                }
            }
        }
        2 => {
            // A full-white line.
            let y = rng.random_range(0..h);
            img[y * w..(y + 1) * w].fill(255);
        }
        3 => {
            for _ in 0..rng.random_range(0..(w * h / 4)) {
                let (x, y) = (rng.random_range(0..w as i64), rng.random_range(0..h as i64));
                set(&mut img, x, y, rng.random_range(0..=255));
            }
        }
        _ => {
            for _ in 0..rng.random_range(0..20) {
                let (x, y) = (rng.random_range(0..w as i64), rng.random_range(0..h as i64));
                set(&mut img, x, y, 255);
            }
        }
    }
    img
}

fn q16(v: f64) -> u32 {
    (v * 65536.0).round() as u32
}

#[test]
fn markers_match_flood_fill_on_thousands_of_random_images() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut total = 0;
    for case in 0..3000 {
        let (w, h) = (rng.random_range(24..80), rng.random_range(24..60));
        let img = random_image(&mut rng, w, h);
        let t = rng.random_range(1..=255);
        let conn = if case % 3 == 0 { Connectivity::Four } else { Connectivity::Eight };
        let config = Config { connectivity: conn, ..Config::new(w as u16, h as u16, u16::from(t)) };
        let (mut ours, flags) = detect::<64, 1024, 4096>(&img, w, h, config);
        assert_eq!(flags, 0, "case {case}: no capacity was exceeded");
        // Emission order: a marker is finished at the line after its last one.
        assert!(ours.windows(2).all(|p| p[0].max_y <= p[1].max_y), "case {case}: emitted in raster order of ends");
        let mut refs = flood_fill(&img, w, h, t, conn);
        assert_eq!(ours.len(), refs.len(), "case {case}: marker count");
        ours.sort_by_key(key_m);
        refs.sort_by_key(key_r);
        for (m, r) in ours.iter().zip(&refs) {
            assert_eq!(key_m(m), key_r(r), "case {case}");
            assert_eq!((m.max_x as usize, m.max_y as usize), (r.max_x, r.max_y), "case {case}: bbox");
            // Eq. 1 in integers is the correctly rounded float reference: bit exact.
            assert_eq!(m.binary_centre_q16().0, q16(r.x), "case {case}: eq. 1 x");
            assert_eq!(m.binary_centre_q16().1, q16(r.y), "case {case}: eq. 1 y");
            assert_eq!(m.weight(), r.weight, "case {case}: grey weight");
            assert_eq!(m.grey_centre_q16().0, q16(r.grey_x), "case {case}: grey x");
            assert_eq!(m.grey_centre_q16().1, q16(r.grey_y), "case {case}: grey y");
            assert!(
                (f64::from(m.second_moments_q8().mu20_q8) - 256.0 * r.mu20).abs() <= 0.5 + 1e-6,
                "case {case}: mu20"
            );
            assert!(
                (f64::from(m.second_moments_q8().mu02_q8) - 256.0 * r.mu02).abs() <= 0.5 + 1e-6,
                "case {case}: mu02"
            );
            assert!((f64::from(m.second_moments_q8().mu11_q8) - 256.0 * r.mu11).abs() <= 1.0, "case {case}: mu11");
            let border = r.min_x == 0 || r.min_y == 0 || r.max_x == w - 1 || r.max_y == h - 1;
            assert_eq!(m.flags & marker_flags::BORDER != 0, border, "case {case}: border flag");
        }
        total += refs.len();
    }
    assert!(total > 10_000, "the images held {total} markers");
}

/// The ring centre against a plain reference: each marker's pixels dilated by 3 × 3,
/// weights max(g − floor, 0). Every pixel of the union of the dilations is counted exactly
/// once over all markers; a marker whose dilation no other marker's touches has exactly
/// the reference sums and its correctly rounded centre. With the floor at the threshold the
/// ring centre is the grey centre.
#[test]
fn ring_centres_match_the_dilated_reference() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let (mut exclusive, mut shared) = (0, 0);
    for case in 0..1500 {
        let (w, h) = (rng.random_range(24..80), rng.random_range(24..60));
        let img = random_image(&mut rng, w, h);
        let t: u8 = rng.random_range(1..=255);
        let conn = if case % 3 == 0 { Connectivity::Four } else { Connectivity::Eight };
        let floor = if case % 5 == 0 { t } else { rng.random_range(0..t) };
        let config = Config {
            connectivity: conn,
            weight_floor: u16::from(floor),
            ..Config::new(w as u16, h as u16, u16::from(t))
        };
        let mut p = FrameProcessor::<64, 1024>::new(config);
        let mut out = MarkerList::<4096>::default();
        let mut above: &[u8] = &[];
        for row in img.chunks(w) {
            p.push_line_u8_after(row, above, &mut out);
            above = row;
        }
        assert_eq!(p.finish_frame(&mut out), 0, "case {case}");
        let mut ours = out.as_slice().to_vec();
        let mut refs = flood_fill(&img, w, h, t, conn);
        assert_eq!(ours.len(), refs.len(), "case {case}");
        ours.sort_by_key(key_m);
        refs.sort_by_key(key_r);
        if floor == t {
            for m in &ours {
                assert_eq!(m.ring_centre_q16(), m.grey_centre_q16(), "case {case}: no ring");
            }
            continue;
        }
        let weight = |i: usize| u64::from(img[i].saturating_sub(floor));
        let dilation = |r: &Reference| {
            let mut d: Vec<usize> = r
                .pixels
                .iter()
                .flat_map(|&i| {
                    let (x, y) = ((i % w) as i64, (i / w) as i64);
                    (-1..=1).flat_map(move |dy| (-1..=1).map(move |dx| (x + dx, y + dy)))
                })
                .filter(|&(x, y)| x >= 0 && y >= 0 && x < w as i64 && y < h as i64)
                .map(|(x, y)| y as usize * w + x as usize)
                .collect();
            d.sort_unstable();
            d.dedup();
            d
        };
        let dilations: Vec<Vec<usize>> = refs.iter().map(dilation).collect();
        let mut count = vec![0u32; w * h];
        for d in &dilations {
            for &i in d {
                count[i] += 1;
            }
        }
        let union: u64 = (0..w * h).filter(|&i| count[i] > 0).map(weight).sum();
        assert_eq!(ours.iter().map(Marker::ring_weight).sum::<u64>(), union, "case {case}: each ring pixel once");
        for (m, d) in ours.iter().zip(&dilations) {
            if d.iter().any(|&i| count[i] > 1) {
                shared += 1;
                continue;
            }
            exclusive += 1;
            let sw: u64 = d.iter().map(|&i| weight(i)).sum();
            let swx: u64 = d.iter().map(|&i| weight(i) * (i % w) as u64).sum();
            let swy: u64 = d.iter().map(|&i| weight(i) * (i / w) as u64).sum();
            assert_eq!(m.ring_weight(), sw, "case {case}: ring weight");
            let centre = |num: u64| (((u128::from(num) << 16) + u128::from(sw / 2)) / u128::from(sw)) as u32;
            assert_eq!(m.ring_centre_q16(), (centre(swx), centre(swy)), "case {case}: ring centre");
        }
    }
    assert!(exclusive > 3000 && shared > 100, "{exclusive} markers with a ring of their own, {shared} sharing");
}

#[test]
fn capacities_overflow_into_flags_not_crashes() {
    let (w, h) = (64, 16);
    // 8 isolated pixels per line on even lines: 64 markers.
    let mut img = vec![0u8; w * h];
    for y in (0..h).step_by(2) {
        for x in (0..w).step_by(8) {
            img[y * w + x] = 255;
        }
    }
    let config = Config::new(w as u16, h as u16, 100);
    let (all, flags) = detect::<64, 64, 1024>(&img, w, h, config);
    assert_eq!((all.len(), flags), (64, 0));
    // Too few output slots: exactly that many markers, flagged.
    let (some, flags) = detect::<64, 64, 10>(&img, w, h, config);
    assert_eq!(some.len(), 10);
    assert_eq!(flags, frame_flags::MARKER_OVERFLOW);
    assert_eq!(some[..], all[..10]);
    // Too few runs per line, and too few open markers: flagged, markers still well-formed.
    let (_, flags) = detect::<4, 64, 1024>(&img, w, h, config);
    assert_eq!(flags & frame_flags::RUN_OVERFLOW, frame_flags::RUN_OVERFLOW);
    let (few, flags) = detect::<64, 3, 1024>(&img, w, h, config);
    assert_ne!(flags & frame_flags::OPEN_OVERFLOW, 0);
    assert!(few.iter().all(|m| m.area == 1 && m.flags & marker_flags::INCOMPLETE != 0));
    // Wrong geometry: a line longer than the width, more lines than the height.
    let mut p = FrameProcessor::<64, 64>::new(Config::new(8, 2, 100));
    let mut out = MarkerList::<16>::default();
    for _ in 0..3 {
        p.push_line_u8(&[255; 20], &mut out);
    }
    assert_ne!(p.finish_frame(&mut out) & frame_flags::GEOMETRY, 0);
    assert_eq!(out.len(), 1);
    assert_eq!((out.as_slice()[0].max_x, out.as_slice()[0].max_y), (7, 1));
}

#[test]
fn accumulators_hold_at_4096_squared_16_bit() {
    let side = MAX_SIDE;
    let n = u128::from(side);
    let config = Config { saturation: u16::MAX, ..Config::new(side, side, 0) };
    let mut p = FrameProcessor::<8, 8>::new(config);
    let mut out = MarkerList::<4>::default();
    let line = vec![u16::MAX; usize::from(side)];
    for _ in 0..side {
        p.push_line_u16(&line, &mut out);
    }
    assert_eq!(p.finish_frame(&mut out), 0);
    let m = out.as_slice()[0];
    assert_eq!(u128::from(m.area), n * n);
    assert_eq!(u128::from(m.weight()), n * n * 65535);
    let centre = ((n - 1) << 16) / 2; // 2047.5 px
    for (x, y) in [m.binary_centre_q16(), m.grey_centre_q16(), m.edge_centre_q16()] {
        assert_eq!((u128::from(x), u128::from(y)), (centre, centre));
    }
    // Variance of a uniform 0..n−1 grid: (n² − 1)/12 px².
    let var_q8 = ((n * n - 1) * 256 + 6) / 12;
    let mu = m.second_moments_q8();
    assert_eq!((u128::from(mu.mu20_q8), u128::from(mu.mu02_q8), mu.mu11_q8), (var_q8, var_q8, 0));
    assert_eq!(m.flags, marker_flags::BORDER | marker_flags::SATURATED);
    // The ring sums at the same size: every pixel weighs 65535 − 0.
    let config = Config { saturation: u16::MAX, weight_floor: 0, ..Config::new(side, side, 1) };
    let mut p = FrameProcessor::<8, 8>::new(config);
    out.clear();
    let mut above: &[u16] = &[];
    for _ in 0..side {
        p.push_line_u16_after(&line, above, &mut out);
        above = &line;
    }
    assert_eq!(p.finish_frame(&mut out), 0);
    let m = out.as_slice()[0];
    assert_eq!(u128::from(m.ring_weight()), n * n * 65535);
    assert_eq!((u128::from(m.ring_centre_q16().0), u128::from(m.ring_centre_q16().1)), (centre, centre));
}

/// A configured side beyond MAX_SIDE is cut to it: the pixels and events past it are
/// flagged, never summed into accumulators whose bounds assume MAX_SIDE (and no panic, even
/// with overflow checks on).
#[test]
fn sides_beyond_the_largest_supported_are_cut_and_flagged() {
    let side = MAX_SIDE + 904;
    let mut p = FrameProcessor::<8, 8>::new(Config::new(side, side, 10));
    assert_eq!((p.config().width, p.config().height), (MAX_SIDE, MAX_SIDE));
    let mut out = MarkerList::<4>::default();
    p.push_line_u8(&vec![200u8; usize::from(side)], &mut out);
    assert_eq!(p.finish_frame(&mut out) & frame_flags::GEOMETRY, frame_flags::GEOMETRY);
    assert_eq!(out.as_slice()[0].area, u32::from(MAX_SIDE));
    let far = EdgeEvent { line: 0, leading: MAX_SIDE, trailing: side, grey: None };
    p.push_edge(&far, &mut out);
    assert_eq!(p.finish_frame(&mut out) & frame_flags::GEOMETRY, frame_flags::GEOMETRY);
}

fn edge_events(img: &[u8], w: usize, t: u8) -> Vec<EdgeEvent> {
    let mut events = Vec::new();
    for (y, row) in img.chunks(w).enumerate() {
        let mut x = 0;
        while x < w {
            if row[x] < t {
                x += 1;
                continue;
            }
            let s = x;
            let (mut weight, mut weight_x, mut sat) = (0u32, 0u64, false);
            while x < w && row[x] >= t {
                let g = u32::from(row[x] - t);
                weight += g;
                weight_x += u64::from(g) * x as u64;
                sat |= row[x] == 255;
                x += 1;
            }
            events.push(EdgeEvent {
                line: y as u16,
                leading: s as u16,
                trailing: x as u16,
                grey: Some(EdgeGrey {
                    weight,
                    weight_x,
                    before: s.checked_sub(1).map(|i| u16::from(row[i])),
                    first: row[s].into(),
                    last: row[x - 1].into(),
                    after: row.get(x).map(|&g| g.into()),
                    saturated: sat,
                }),
            });
        }
    }
    events
}

#[test]
fn edge_events_give_the_same_markers_as_pixels() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for case in 0..500 {
        let (w, h) = (rng.random_range(24..80), rng.random_range(24..60));
        let img = random_image(&mut rng, w, h);
        let t = rng.random_range(1..=255);
        let config = Config::new(w as u16, h as u16, u16::from(t));
        let (pixels, f1) = detect::<64, 1024, 4096>(&img, w, h, config);
        let events = edge_events(&img, w, t);
        let (from_events, f2) = detect_events(&events, config);
        assert_eq!((f1, f2), (0, 0));
        assert_eq!(from_events, pixels, "case {case}");
        // Without grey values the binary centre is unchanged.
        let bare_events: Vec<EdgeEvent> = events.iter().map(|e| EdgeEvent { grey: None, ..*e }).collect();
        let (bare, _) = detect_events(&bare_events, config);
        assert_eq!(bare.len(), pixels.len(), "case {case}");
        for (a, b) in bare.iter().zip(&pixels) {
            assert_eq!((a.binary_centre_q16(), a.area), (b.binary_centre_q16(), b.area));
            assert_eq!((a.min_x, a.min_y, a.max_x, a.max_y), (b.min_x, b.min_y, b.max_x, b.max_y));
            assert_eq!(a.second_moments_q8(), b.second_moments_q8(), "case {case}");
            // A comparator knows no grey values: no saturation flag, eq. 1 for every centre.
            assert_eq!(a.flags, b.flags & !marker_flags::SATURATED, "case {case}");
            assert_eq!(a.edge_centre_q16(), b.binary_centre_q16(), "integer edges = eq. 1");
            assert_eq!(a.grey_centre_q16(), b.binary_centre_q16());
        }
        // Some events with grey values, some without: the extents and eq. 1 are the pixels',
        // and a marker with any run lacking grey values falls back to eq. 1 for its edges.
        let mixed: Vec<EdgeEvent> =
            events.iter().map(|e| if rng.random_bool(0.5) { EdgeEvent { grey: None, ..*e } } else { *e }).collect();
        let (mixed_markers, _) = detect_events(&mixed, config);
        assert_eq!(mixed_markers.len(), pixels.len(), "case {case}");
        for (a, b) in mixed_markers.iter().zip(&pixels) {
            assert_eq!((a.binary_centre_q16(), a.area), (b.binary_centre_q16(), b.area));
            assert_eq!(a.second_moments_q8(), b.second_moments_q8(), "case {case}");
            assert!(
                a.edge_centre_q16() == b.edge_centre_q16() || a.edge_centre_q16() == a.binary_centre_q16(),
                "case {case}: edge centre from some runs' edges only"
            );
        }
    }
    // Out-of-order events are dropped and flagged.
    let mut p = FrameProcessor::<8, 8>::new(Config::new(16, 4, 10));
    let mut out = MarkerList::<8>::default();
    p.push_edge(&EdgeEvent { line: 2, leading: 3, trailing: 5, grey: None }, &mut out);
    p.push_edge(&EdgeEvent { line: 1, leading: 3, trailing: 5, grey: None }, &mut out);
    p.push_edge(&EdgeEvent { line: 2, leading: 9, trailing: 40, grey: None }, &mut out);
    assert_eq!(p.finish_frame(&mut out), frame_flags::GEOMETRY);
    assert_eq!(out.len(), 1);
}

#[test]
fn edge_interpolation_finds_the_threshold_crossing() {
    // A linear ramp 0, 40, 80, 120, 160 … crosses t = 100 at x = 2.5.
    let row: Vec<u8> =
        (0..12).map(|x| (40 * x.min(6)) as u8).rev().chain((0..12).map(|x| (40 * x.min(6)) as u8)).collect();
    let config = Config::new(row.len() as u16, 1, 100);
    let (m, _) = detect::<8, 8, 8>(&row, row.len(), 1, config);
    // Bright pixels 0..=8 and 15..=23 of the mirrored ramp: two markers; the first spans
    // the left end (border), the second starts at the crossing 12 + 2.5 = 14.5.
    assert_eq!(m.len(), 2);
    let right = m[1];
    let expected_lead = 14.5;
    let expected_trail = 23.5; // border: the pixel edge
    let centre = f64::midpoint(expected_lead, expected_trail);
    assert!(
        (f64::from(right.edge_centre_q16().0) / 65536.0 - centre).abs() < 1.0 / 256.0,
        "{}",
        right.edge_centre_q16().0
    );
    // Both edges interpolated: 0 0 40 80 120 160 120 80 40 0 crosses 100 at 3.5 and 6.5.
    let row = [0u8, 0, 40, 80, 120, 160, 120, 80, 40, 0];
    let (m, _) = detect::<8, 8, 8>(&row, row.len(), 1, Config::new(row.len() as u16, 1, 100));
    assert_eq!(m.len(), 1);
    assert!((f64::from(m[0].edge_centre_q16().0) / 65536.0 - 5.0).abs() < 1.0 / 256.0, "{}", m[0].edge_centre_q16().0);
    let asym = [0u8, 0, 0, 90, 200, 200, 150, 60, 0, 0];
    // Bright pixels 4..=6; crossings at 3 + 10/110 and 6 + 50/90.
    let (m, _) = detect::<8, 8, 8>(&asym, asym.len(), 1, Config::new(asym.len() as u16, 1, 100));
    let expected = f64::midpoint(3.0 + 10.0 / 110.0, 6.0 + 50.0 / 90.0);
    assert!(
        (f64::from(m[0].edge_centre_q16().0) / 65536.0 - expected).abs() < 1.0 / 256.0,
        "{}",
        m[0].edge_centre_q16().0
    );
    // Edge events whose grey values contradict the threshold (corrupt input): a marker, no panic.
    let mut p = FrameProcessor::<8, 8>::new(Config::new(64, 4, 100));
    let mut out = MarkerList::<8>::default();
    for (first, before) in [(0u16, Some(99u16)), (65535, Some(0)), (50, Some(99)), (100, None)] {
        let grey =
            EdgeGrey { weight: u32::MAX, weight_x: u64::MAX, before, first, last: 0, after: Some(99), saturated: true };
        for line in 0..4 {
            p.push_edge(&EdgeEvent { line, leading: 10, trailing: 12, grey: Some(grey) }, &mut out);
        }
        p.finish_frame(&mut out);
    }
    assert_eq!(out.len(), 4);
    // Sums held to what pixels could give: the grey centre stays within the runs.
    assert!(out.as_slice().iter().all(|m| (10..12).contains(&(m.grey_centre_q16().0 >> 16))), "{:?}", out.as_slice());
}

/// The wire scaling in 32-bit parts equals round(q16·α/2¹⁶) in 64 bits, clamped to 15 bits.
#[test]
fn wire_scaling_is_exact() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for i in 0..200_000 {
        let q16: u32 = if i % 2 == 0 { rng.random() } else { rng.random_range(0..4096 << 16) };
        let alpha: u16 = if i % 3 == 0 { rng.random() } else { wire::scale_factor(rng.random_range(2..=4096)) };
        let expected = ((u64::from(q16) * u64::from(alpha) + 0x8000) >> 16).min(0x7fff) as u16;
        assert_eq!(WireMarker::scaled(q16, q16, 1, 0, alpha, alpha).x, expected, "q16 {q16}, alpha {alpha}");
    }
}

#[test]
fn wire_packets_round_trip() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut buf = [0u8; wire::MAX_PACKET_BYTES];
    let mut dec = Decoder::<{ wire::MAX_PACKET_BYTES }>::default();
    for _ in 0..500 {
        let n = rng.random_range(0..200);
        let markers: Vec<WireMarker> = (0..n)
            .map(|_| WireMarker {
                x: rng.random_range(0..0x8000),
                y: rng.random_range(0..0x8000),
                area: rng.random_range(0..4096),
                flags: rng.random_range(0..16),
            })
            .collect();
        let header =
            FrameHeader { camera: rng.random(), status: rng.random(), frame: rng.random(), timestamp_us: rng.random() };
        let len = wire::encode_frame(&header, markers.iter().copied(), &mut buf).unwrap();
        assert_eq!(buf[..len - 1].iter().position(|&b| b == 0), None, "only the delimiter is zero");
        let mut got = None;
        for &b in &buf[..len] {
            if let Some(r) = dec.push(b) {
                match r.unwrap() {
                    Packet::Frame { header: h, markers: m } => got = Some((h, m.iter().collect::<Vec<_>>())),
                    other => panic!("unexpected {other:?}"),
                }
            }
        }
        assert_eq!(got, Some((header, markers)));
    }
    let mut d = StreamDescription { rate_millihz: 100_000, camera_count: 6, ..Default::default() };
    for (i, c) in d.cameras.iter_mut().take(6).enumerate() {
        *c = CameraDescription {
            width: 604,
            height: 288,
            alpha_x: scale_factor(604),
            alpha_y: scale_factor(288),
            threshold: 60 + i as u16,
            method: CentreMethod::Grey,
            bits: 8,
        };
    }
    let len = wire::encode_description(&d, &mut buf).unwrap();
    let got: Vec<_> = buf[..len]
        .iter()
        .filter_map(|&b| {
            dec.push(b).map(|r| match r.unwrap() {
                Packet::Description(x) => x,
                _ => panic!(),
            })
        })
        .collect();
    assert_eq!(got, vec![d]);
    for c in [Command::SetThreshold { camera: 2, threshold: 60 }, Command::Start, Command::Stop, Command::Describe] {
        let len = wire::encode_command(&c, &mut buf).unwrap();
        let got: Vec<_> =
            buf[..len].iter().filter_map(|&b| dec.push(b).map(|r| r.unwrap() == Packet::Command(c))).collect();
        assert_eq!(got, vec![true]);
    }
    assert_eq!(
        wire::encode_frame(&FrameHeader::default(), [WireMarker::default(); 10], &mut buf[..20]),
        Err(wire::EncodeError::BufferTooSmall)
    );
    assert_eq!((scale_factor(604), scale_factor(288), scale_factor(4096)), (54, 114, 8));
    assert_eq!(dec.stats().rejected, 0);
}

#[test]
fn decoder_survives_random_bytes() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut dec = Decoder::<256>::default();
    let mut accepted = 0;
    for _ in 0..200_000 {
        let b = if rng.random_bool(0.02) { 0 } else { rng.random() };
        if let Some(Ok(_)) = dec.push(b) {
            accepted += 1;
        }
    }
    assert_eq!(accepted, 0, "random bytes never pass the CRC");
    assert!(dec.stats().rejected > 1000);
}

#[test]
fn corruption_costs_only_the_packets_it_hits() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut stream = Vec::new();
    let mut spans = Vec::new(); // byte range of each packet, delimiter included
    let mut sent = Vec::new();
    let mut buf = [0u8; wire::MAX_PACKET_BYTES];
    for frame in 0..3000u32 {
        let n = rng.random_range(0..40);
        let markers: Vec<WireMarker> =
            (0..n).map(|_| WireMarker { x: rng.random_range(0..0x8000), y: rng.random(), area: 7, flags: 0 }).collect();
        let header =
            FrameHeader { camera: (frame % 6) as u8, status: 0, frame, timestamp_us: u64::from(frame) * 10_000 };
        let len = wire::encode_frame(&header, markers.iter().copied(), &mut buf).unwrap();
        spans.push(stream.len()..stream.len() + len);
        stream.extend_from_slice(&buf[..len]);
        sent.push((header, markers));
    }
    // Corrupt ~5 % of the packets: bit flips, dropped bytes, inserted bytes.
    let mut hit = vec![false; sent.len()];
    let mut corrupted = Vec::with_capacity(stream.len());
    let mut edits = std::collections::BTreeMap::new();
    for _ in 0..150 {
        edits.insert(rng.random_range(0..stream.len()), rng.random_range(0..3u8));
    }
    for (i, &b) in stream.iter().enumerate() {
        match edits.get(&i) {
            Some(0) => corrupted.push(b ^ (1 << rng.random_range(0..8))),
            Some(1) => {}
            Some(_) => {
                corrupted.push(rng.random());
                corrupted.push(b);
            }
            None => corrupted.push(b),
        }
        if edits.contains_key(&i) {
            let k = spans.partition_point(|s| s.end <= i);
            hit[k] = true;
            // A damaged delimiter joins this packet to the next one.
            if i + 1 == spans[k].end && k + 1 < hit.len() {
                hit[k + 1] = true;
            }
        }
    }
    let mut dec = Decoder::<{ wire::MAX_PACKET_BYTES }>::default();
    let mut received = Vec::new();
    for &b in &corrupted {
        if let Some(Ok(Packet::Frame { header, markers })) = dec.push(b) {
            received.push((header, markers.iter().collect::<Vec<_>>()));
        }
    }
    let expected: Vec<_> = sent.iter().zip(&hit).filter(|(_, h)| !**h).map(|(p, _)| p.clone()).collect();
    // Every unhit packet arrives intact, in order; a hit packet may survive only if the
    // damage cancelled out (an inserted byte equal to … never with a CRC): none do.
    assert_eq!(received.len(), expected.len(), "lost exactly the hit packets");
    assert_eq!(received, expected);
    let lost = hit.iter().filter(|h| **h).count() as u64;
    assert!(
        dec.stats().rejected >= lost.saturating_sub(lost / 2) && dec.stats().rejected <= lost + 150,
        "{:?} lost {lost}",
        dec.stats()
    );
}

#[test]
fn dark_skip_finds_every_first_bright_pixel() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let backing: Vec<u8> = (0..4096).map(|_| rng.random_range(0..=255u8)).collect();
    for _ in 0..20_000 {
        let (a, len) = (rng.random_range(0..64), rng.random_range(0..700));
        let t: u8 = rng.random();
        let mut line = backing[a..a + len].to_vec();
        // Mostly dark lines with a few bright pixels, so that the block skip is exercised.
        for p in &mut line {
            *p = if rng.random_bool(0.995) { *p % t.max(1) } else { *p };
        }
        let from = rng.random_range(0..=len);
        let naive = line[from..].iter().position(|&p| p >= t).map_or(len, |i| from + i);
        assert_eq!(scan::first_bright_for_tests(&line, from, t), naive, "t {t} from {from} len {len}");
    }
}
