//! Whitted's scene (`examples/whitted.toml`) against a ray tracer written here in f64 that
//! shares no code with the engine: the same spheres, shell, floor, checker, Phong shading,
//! shadow rays attenuated by each glass crossing, mirror reflection, Schlick's Fresnel term
//! and Snell's law to the same depth, and the camera's adaptive anti-aliasing. Pixels whose
//! samples all follow the same path through the scene (the same objects, checker cells,
//! shadow outcomes and total internal reflections), away from every edge, must match to
//! 2e-3; the others straddle a discontinuity, where f32 and f64 may go different ways.

mod shared;

use shared::v3::*;

use std::path::{Path, PathBuf};

fn manifest(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

// The scene as whitted.toml gives it.
const METAL: (V3, f64) = ([-1.2, 1.0, 0.5], 1.0);
const GLASS: (V3, f64, f64) = ([1.3, 1.0, -0.5], 1.0, 0.95);
const LIGHT: V3 = [-4.0, 8.0, -4.0];
const AMBIENT: f64 = 0.15;
const HORIZON: V3 = [0.85, 0.9, 1.0];
const ZENITH: V3 = [0.25, 0.45, 0.85];
const EPS: f64 = 0.001;
const MAX_DEPTH: u32 = 6;
const AA: f64 = 0.1;
const CHECK_A: V3 = [0.9, 0.9, 0.85];
const CHECK_B: V3 = [0.2, 0.25, 0.6];
const KD: V3 = [0.45, 0.45, 0.5];
const KS: f64 = 0.6;
const EXP: f64 = 40.0;
const REFLECT: f64 = 0.55;
const IOR: f64 = 1.5;
const TINT: f64 = 0.85;
/// How near a decision (an edge, a tangent, a threshold) must be to count as too close to
/// call.
const MARGIN: f64 = 1e-4;

/// The two roots of |o + t d - c| = r (d need not be unit), and whether the ray is within
/// MARGIN of tangent.
fn roots(o: V3, d: V3, c: V3, r: f64) -> Option<(f64, f64, bool)> {
    let oc = sub(o, c);
    let a = dot(d, d);
    let b = dot(oc, d);
    let disc = b * b - a * (dot(oc, oc) - r * r);
    let close = disc.abs() < MARGIN * a;
    if disc < 0.0 {
        return close.then_some((f64::NAN, f64::NAN, true));
    }
    let s = disc.sqrt();
    Some(((-b - s) / a, (-b + s) / a, close))
}

#[derive(Clone, Copy, PartialEq, Debug)]
enum Obj {
    Metal,
    /// Crossing 0 to 3 of the shell.
    Glass(u8),
    Floor(i64, i64),
}

struct Hit {
    t: f64,
    obj: Obj,
    n: V3,
}

/// The nearest hit in (tmin, tmax), and whether any decision was too close to call.
fn nearest(o: V3, d: V3, tmin: f64, tmax: f64, close: &mut bool) -> Option<Hit> {
    let inside = |t: f64| t > tmin && t < tmax;
    let near_end = |t: f64| (t - tmin).abs() < MARGIN || (t - tmax).abs() < MARGIN;
    let mut best: Option<Hit> = None;
    let take = |h: Hit, best: &mut Option<Hit>| {
        if best.as_ref().is_none_or(|b| h.t < b.t) {
            *best = Some(h);
        }
    };
    if let Some((t0, t1, c)) = roots(o, d, METAL.0, METAL.1) {
        *close |= c || near_end(t0) || near_end(t1);
        for t in [t0, t1] {
            if inside(t) {
                let n = normalize(sub(add(o, scale(d, t)), METAL.0));
                take(
                    Hit {
                        t,
                        obj: Obj::Metal,
                        n,
                    },
                    &mut best,
                );
                break;
            }
        }
    }
    if let Some((t0, t3, c)) = roots(o, d, GLASS.0, GLASS.1) {
        *close |= c;
        let mut ts = vec![(t0, 0u8, 1.0), (t3, 3, 1.0)];
        if let Some((t1, t2, ci)) = roots(o, d, GLASS.0, GLASS.2) {
            *close |= ci;
            if !t1.is_nan() {
                ts.push((t1, 1, -1.0));
                ts.push((t2, 2, -1.0));
            }
        }
        ts.sort_by_key(|c| c.1);
        for (t, k, sign) in ts {
            *close |= near_end(t);
            if inside(t) {
                let n = scale(normalize(sub(add(o, scale(d, t)), GLASS.0)), sign);
                take(
                    Hit {
                        t,
                        obj: Obj::Glass(k),
                        n,
                    },
                    &mut best,
                );
                break;
            }
        }
    }
    // The floor y = 0 over [-8, 8]^2, 16 checker cells a side.
    if d[1] != 0.0 {
        let t = -o[1] / d[1];
        let p = add(o, scale(d, t));
        let (u, v) = ((p[0] + 8.0) / 16.0, (p[2] + 8.0) / 16.0);
        let on = (0.0..=1.0).contains(&u) && (0.0..=1.0).contains(&v);
        if inside(t) && on {
            let (cu, cv) = (u * 16.0, v * 16.0);
            let frac = |x: f64| (x - x.round()).abs();
            *close |= frac(cu) < MARGIN * 16.0 || frac(cv) < MARGIN * 16.0 || near_end(t);
            let obj = Obj::Floor(cu.floor() as i64, cv.floor() as i64);
            take(
                Hit {
                    t,
                    obj,
                    n: [0.0, 1.0, 0.0],
                },
                &mut best,
            );
        }
    }
    best
}

/// What the shadow ray from `p` toward the light lets through: 0 past the metal sphere or
/// the floor, else the tint to the power of the shell crossings.
fn shadow(p: V3, sig: &mut Vec<i64>, close: &mut bool) -> (V3, f64) {
    let l = sub(LIGHT, p);
    let dist = dot(l, l).sqrt();
    let l = normalize(l);
    let inside = |t: f64| t > EPS && t < dist;
    let mut att = 1.0;
    if let Some((t0, t1, c)) = roots(p, l, METAL.0, METAL.1) {
        *close |= c;
        if inside(t0) || inside(t1) {
            att = 0.0;
        }
    }
    if l[1] < 0.0 {
        att = 0.0;
    }
    let mut crossings = 0;
    for r in [GLASS.1, GLASS.2] {
        if let Some((t0, t1, c)) = roots(p, l, GLASS.0, r) {
            *close |= c;
            crossings += inside(t0) as i32 + inside(t1) as i32;
        }
    }
    att *= TINT.powi(crossings);
    sig.push(if att == 0.0 { -1 } else { crossings as i64 });
    (l, att)
}

fn phong(base: V3, ks: f64, exp: f64, n: V3, l: V3, v: V3, att: f64) -> V3 {
    let nl = dot(n, l).max(0.0);
    let r = sub(scale(n, 2.0 * dot(n, l)), l);
    let spec = ks * dot(r, v).max(0.0).powf(exp);
    add(
        scale(base, AMBIENT),
        scale(add(scale(base, nl), [spec; 3]), att),
    )
}

fn radiance(o: V3, d: V3, tmin: f64, depth: u32, sig: &mut Vec<i64>, close: &mut bool) -> V3 {
    let Some(h) = nearest(o, d, tmin, f64::INFINITY, close) else {
        sig.push(0);
        let y = normalize(d)[1].max(0.0);
        return add(HORIZON, scale(sub(ZENITH, HORIZON), y));
    };
    let p = add(o, scale(d, h.t));
    let v = scale(d, -1.0);
    match h.obj {
        Obj::Floor(cu, cv) => {
            sig.extend([4, cu, cv]);
            let n = if dot(h.n, d) > 0.0 {
                scale(h.n, -1.0)
            } else {
                h.n
            };
            let base = if (cu + cv) % 2 != 0 { CHECK_B } else { CHECK_A };
            let (l, att) = shadow(p, sig, close);
            phong(base, 0.0, 1.0, n, l, v, att)
        }
        Obj::Metal => {
            sig.push(1);
            let (l, att) = shadow(p, sig, close);
            let mut c = phong(KD, KS, EXP, h.n, l, v, att);
            if depth < MAX_DEPTH {
                let r = sub(d, scale(h.n, 2.0 * dot(d, h.n)));
                let rc = radiance(p, r, EPS, depth + 1, sig, close);
                c = add(c, scale(rc, REFLECT));
            }
            c
        }
        Obj::Glass(k) => {
            sig.push(10 + k as i64);
            if depth >= MAX_DEPTH {
                return [0.0; 3];
            }
            let mut n = h.n;
            let mut cosi = dot(d, n);
            let entering = cosi < 0.0;
            if !entering {
                n = scale(n, -1.0);
                cosi = -cosi;
            }
            let cosi = -cosi;
            let eta = if entering { 1.0 / IOR } else { IOR };
            let sin2 = (1.0 - cosi * cosi) * eta * eta;
            let tir = sin2 > 1.0;
            *close |= (sin2 - 1.0).abs() < 1e-3;
            sig.push(tir as i64);
            let r0 = ((1.0 - IOR) / (1.0 + IOR)).powi(2);
            let f = if tir {
                1.0
            } else {
                r0 + (1.0 - r0) * (1.0 - cosi).powi(5)
            };
            let r = sub(d, scale(n, 2.0 * dot(d, n)));
            let mut c = scale(radiance(p, r, EPS, depth + 1, sig, close), f);
            if !tir {
                let t = normalize(add(
                    scale(d, eta),
                    scale(n, eta * cosi - (1.0 - sin2).sqrt()),
                ));
                c = add(
                    c,
                    scale(radiance(p, t, EPS, depth + 1, sig, close), 1.0 - f),
                );
            }
            c
        }
    }
}

#[test]
fn whitted_matches_an_f64_ray_tracer_away_from_edges() {
    let path = manifest("../../examples/whitted.toml");
    let mut scene = rtx_scene::load(&path).unwrap();
    let size = [64u32, 48];
    let cache = rtx_jit::Cache::new();
    let jit = rtx_jit::Jit::new(&cache, Default::default());
    let img = scene
        .render(&rtx_scene::RenderOptions {
            size: Some(size),
            executor: Some(&jit),
            ..Default::default()
        })
        .unwrap()
        .rgba;
    let cam = scene.camera().unwrap();
    let (fwd, right, up) = cam.frame();
    let th = (cam.fov_y_deg.to_radians() / 2.0).tan();
    let [w, h] = size.map(f64::from);
    // The samples of pass m (m x m at the centres of an m x m grid of the pixel).
    let pass = |x: u32, y: u32, m: u32| {
        let mut out = Vec::new();
        for k in 0..m * m {
            let ox = ((k % m) as f64 + 0.5) / m as f64;
            let oy = ((k / m) as f64 + 0.5) / m as f64;
            let dx = 2.0 * (x as f64 + ox) / w - 1.0;
            let dy = 2.0 * (y as f64 + oy) / h - 1.0;
            let d = normalize(add(
                fwd,
                add(scale(right, dx * th * w / h), scale(up, -dy * th)),
            ));
            let (mut sig, mut close) = (Vec::new(), false);
            let c = radiance(cam.eye, d, 0.0, 0, &mut sig, &mut close);
            out.push((c, sig, close));
        }
        out
    };
    let (mut checked, mut skipped, mut refined) = (0, 0, 0);
    let mut seen = [0usize; 5];
    for y in 0..size[1] {
        for x in 0..size[0] {
            let mut samples = pass(x, y, 2);
            let lum: Vec<f64> = samples.iter().map(|s| dot(s.0, [1.0 / 3.0; 3])).collect();
            let spread = lum.iter().cloned().fold(f64::MIN, f64::max)
                - lum.iter().cloned().fold(f64::MAX, f64::min);
            if (spread - AA).abs() < 0.01 {
                skipped += 1;
                continue;
            }
            if spread > AA {
                samples = pass(x, y, 4);
                refined += 1;
            }
            let same = samples.iter().all(|s| s.1 == samples[0].1 && !s.2);
            if !same {
                skipped += 1;
                continue;
            }
            let n = samples.len() as f64;
            let want = samples
                .iter()
                .fold([0.0; 3], |a, s| add(a, s.0))
                .map(|v| v / n);
            let px = &img[4 * (y * size[0] + x) as usize..][..3];
            for c in 0..3 {
                assert!(
                    (px[c] as f64 - want[c]).abs() < 2e-3,
                    "pixel ({x}, {y}) channel {c}: {} against {} in f64 (path {:?})",
                    px[c],
                    want[c],
                    samples[0].1
                );
            }
            checked += 1;
            let first = match samples[0].1[0] {
                0 => 0,
                1 => 1,
                4 => 2,
                _ => 3,
            };
            seen[first] += 1;
            // Floor pixels in the glass ball's partial shadow: [4, cell, cell, crossings].
            let sig = &samples[0].1;
            if sig[0] == 4 && sig[3] > 0 {
                seen[4] += 1;
            }
        }
    }
    eprintln!(
        "{checked} pixels checked (first sky, metal, floor, glass; floor in a glass shadow: \
         {seen:?}), {skipped} skipped, {refined} refined"
    );
    // At 64x48 a pixel spans up to half a checker cell of the far floor, so about a quarter
    // of the pixels straddle a checker edge, a silhouette or a shadow's edge.
    let pixels = (size[0] * size[1]) as usize;
    assert!(
        checked * 3 > pixels * 2,
        "only {checked} of {pixels} pixels checked"
    );
    assert!(seen.iter().all(|&n| n > 10), "pixels by kind: {seen:?}");
}
