//! `rtxc bench --accuracy`: every precision mode on the same rays, for each scene as given
//! and moved far from the origin: speed (primary rays, closest hit), the ratio to the
//! default mode, disagreement with the f64 mode (the reference), the relative error of `t`,
//! leaks and double hits of rays aimed at shared edges and vertices, and the
//! self-intersection of spawned rays with a user epsilon and with `offset_ray`
//! (definitions: `rtx_apps::accuracy`). Prints a table, and writes it as CSV and as an SVG
//! plot of speed against error, one point per mode and placement.

use crate::bench::BenchArgs;
use rtx_apps::accuracy::{self, Spawn};
use rtx_apps::rays;
use rtx_host::{BuildQuality, Context, Precision, RayPrecision, TriangleTest};
use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

/// The modes, the default first.
const MODES: [Precision; 3] = [
    Precision {
        rays: RayPrecision::F32,
        triangles: TriangleTest::Watertight,
    },
    Precision {
        rays: RayPrecision::F32,
        triangles: TriangleTest::Fast,
    },
    Precision {
        rays: RayPrecision::F64,
        triangles: TriangleTest::Watertight,
    },
];

/// One row: a mode on a scene at a placement.
struct Row {
    scene: String,
    placement: String,
    mode: Precision,
    mrays: f64,
    ratio: f64,
    /// AO rays (occlusion, incoherent): Mrays/s and the ratio to the default.
    ao_mrays: f64,
    ao_ratio: f64,
    /// AO rays whose occlusion differs from the f64 mode's.
    ao_disagree: usize,
    ao_rays: usize,
    agree: accuracy::Agreement,
    edges: accuracy::EdgeCounts,
    acne_eps: (usize, usize),
    acne_offset: (usize, usize),
}

pub fn run(a: &BenchArgs) -> ExitCode {
    match measure(a) {
        Ok(rows) => {
            print_table(&rows, a);
            if let Err(e) = write_csv(&a.csv, &rows).and_then(|_| plot(&a.plot, &rows)) {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
            eprintln!("wrote {} and {}", a.csv.display(), a.plot.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn measure(a: &BenchArgs) -> Result<Vec<Row>, String> {
    let quality = BuildQuality::from_name(&a.quality)
        .ok_or("--quality: expected none, fast, sah or sah_splits")?;
    let mut rows = Vec::new();
    let mut scenes = Vec::new();
    for dir in &a.scenes {
        scenes.push(crate::bench::load_scene(dir)?);
    }
    if let Some(r) = a.icosphere {
        let cam = rtx_scene::Camera {
            eye: [0.3 * r, 0.5 * r, 3.0 * r],
            look_at: [0.0; 3],
            up: [0.0, 1.0, 0.0],
            fov_y_deg: 45.0,
        };
        scenes.push((
            format!("icosphere r={r}"),
            accuracy::icosphere(5, r, [0.0; 3]),
            cam,
        ));
    }
    for (name, mesh, cam) in scenes {
        for far in [0.0, a.far] {
            let offset = [far; 3];
            let mesh = if far == 0.0 {
                mesh.clone()
            } else {
                accuracy::moved(&mesh, 1.0, offset)
            };
            let mut cam = cam;
            cam.eye = [0, 1, 2].map(|k| cam.eye[k] + offset[k]);
            cam.look_at = [0, 1, 2].map(|k| cam.look_at[k] + offset[k]);
            let placement = if far == 0.0 {
                "as given".to_string()
            } else {
                format!("moved by {far:e}")
            };
            eprintln!("{name}, {placement}: measuring");
            rows.extend(placement_rows(a, quality, &name, &placement, mesh, &cam)?);
        }
    }
    Ok(rows)
}

fn placement_rows(
    a: &BenchArgs,
    quality: BuildQuality,
    name: &str,
    placement: &str,
    mesh: rtx_host::TriangleMesh,
    cam: &rtx_scene::Camera,
) -> Result<Vec<Row>, String> {
    let e = |e: rtx_host::HostError| e.to_string();
    let mut ctx =
        Context::new(rtx_reader::parse_and_verify("").expect("the empty module verifies"));
    ctx.config.threads = a.threads;
    let g = ctx.create_triangles("mesh", mesh.clone()).map_err(e)?;
    let i = ctx.create_instance("mesh", g, vec![]).map_err(e)?;
    let acc = ctx.create_acceleration(quality);
    let root = ctx.create_geometry_group("mesh", vec![i], acc).map_err(e)?;
    ctx.build().map_err(e)?;
    let primary = rays::primary_rays(cam, a.width, a.height);
    // Rays aimed at shared edges from nearby (a hundredth of the scene's extent), so that
    // most see their point rather than a wall in front of it.
    let edge = accuracy::edge_rays(&mesh, a.edge_rays, 0.01, 5);
    if let Some(dir) = &a.dump_edge_rays {
        let folder = dir.join(format!("{name}-{}", placement.replace(' ', "-")));
        dump(&folder, &mesh, &edge)?;
    }
    let diag = {
        let (lo, hi) = mesh.vertices.iter().fold(
            ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]),
            |(lo, hi), p| {
                (
                    [0, 1, 2].map(|k| lo[k].min(p[k] as f64)),
                    [0, 1, 2].map(|k| hi[k].max(p[k] as f64)),
                )
            },
        );
        (0..3).map(|k| (hi[k] - lo[k]).powi(2)).sum::<f64>().sqrt()
    };
    // The peers' AO epsilon: 1e-4 of the scene's diagonal.
    let eps = Spawn::Epsilon(1e-4 * diag);
    ctx.config.precision = MODES[2];
    let reference = ctx.query_batch(root, &primary, false).map_err(e)?;
    // The peers' AO rays from the reference's hits: the same rays for every mode.
    let h: Vec<Option<(f64, u32)>> = reference
        .iter()
        .map(|x| x.map(|x| (x.t, x.primitive)))
        .collect();
    let ao = rays::ao_rays(&mesh, &primary, &h, a.ao, 1234);
    let ao_reference = ctx.query_batch(root, &ao, true).map_err(e)?;
    // Timed interleaved, the fastest of the repeats per mode.
    let mut best = [f64::INFINITY; 3];
    let mut ao_best = [f64::INFINITY; 3];
    let mut answers = vec![Vec::new(); 3];
    let mut ao_answers = vec![Vec::new(); 3];
    for _ in 0..a.repeats {
        for (m, mode) in MODES.iter().enumerate() {
            ctx.config.precision = *mode;
            let t = Instant::now();
            answers[m] = ctx.query_batch(root, &primary, false).map_err(e)?;
            best[m] = best[m].min(t.elapsed().as_secs_f64());
            let t = Instant::now();
            ao_answers[m] = ctx.query_batch(root, &ao, true).map_err(e)?;
            ao_best[m] = ao_best[m].min(t.elapsed().as_secs_f64());
        }
    }
    let mut rows = Vec::new();
    for (m, mode) in MODES.iter().enumerate() {
        ctx.config.precision = *mode;
        let hits = &answers[m];
        rows.push(Row {
            scene: name.to_string(),
            placement: placement.to_string(),
            mode: *mode,
            mrays: primary.len() as f64 / best[m] / 1e6,
            ratio: best[0] / best[m],
            ao_mrays: ao.len() as f64 / ao_best[m] / 1e6,
            ao_ratio: ao_best[0] / ao_best[m],
            ao_disagree: ao_answers[m]
                .iter()
                .zip(&ao_reference)
                .filter(|(x, y)| x.is_some() != y.is_some())
                .count(),
            ao_rays: ao.len(),
            agree: accuracy::agreement(hits, &reference),
            edges: accuracy::count_edge_hits(&ctx, root, &edge).map_err(e)?,
            acne_eps: accuracy::acne(&ctx, root, &mesh, &primary, hits, eps, 9).map_err(e)?,
            acne_offset: accuracy::acne(&ctx, root, &mesh, &primary, hits, Spawn::Offset, 9)
                .map_err(e)?,
        });
    }
    Ok(rows)
}

/// The files `scripts/embree_edge_leaks.c` reads (see its comment), little-endian.
fn dump(
    dir: &Path,
    mesh: &rtx_host::TriangleMesh,
    rays: &[accuracy::EdgeRay],
) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let f32s = |v: &mut Vec<u8>, x: f32| v.extend(x.to_le_bytes());
    let mut vb = Vec::new();
    mesh.vertices
        .iter()
        .flatten()
        .for_each(|&x| f32s(&mut vb, x));
    let mut ib = Vec::new();
    mesh.indices
        .iter()
        .flatten()
        .for_each(|&i| ib.extend(i.to_le_bytes()));
    let (mut rb, mut ob) = (Vec::new(), Vec::new());
    for r in rays {
        for x in r.ray.origin.iter().chain(&r.ray.direction) {
            f32s(&mut rb, *x as f32);
        }
        f32s(&mut rb, r.target as f32);
        ob.extend((r.owners.len() as u32).to_le_bytes());
        r.owners.iter().for_each(|&o| ob.extend(o.to_le_bytes()));
    }
    for (name, bytes) in [
        ("vertices.f32", vb),
        ("indices.u32", ib),
        ("edge_rays.f32", rb),
        ("owners.u32", ob),
    ] {
        rtx_scene::image::write_atomically(&dir.join(name), &bytes)?;
    }
    Ok(())
}

fn rate((n, k): (usize, usize)) -> f64 {
    if n == 0 {
        0.0
    } else {
        k as f64 / n as f64
    }
}

fn print_table(rows: &[Row], a: &BenchArgs) {
    println!(
        "{}x{} primary rays (closest hit), {} edge rays, threads: {}",
        a.width,
        a.height,
        a.edge_rays,
        a.threads.map_or("all".to_string(), |n| n.to_string())
    );
    println!("| scene | placement | mode | primary Mrays/s | vs default | AO Mrays/s | vs default | hit/miss vs f64 | AO occlusion vs f64 | mean rel. error of t | max rel. error of t | edge rays | leaks | double hits | acne, epsilon 1e-4 diag | acne, offset_ray |");
    println!("|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for r in rows {
        println!(
            "| {} | {} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.4} % | {:.4} % | {:.2e} | {:.2e} | {} | {} | {} | {:.3} % | {:.3} % |",
            r.scene,
            r.placement,
            r.mode.label(),
            r.mrays,
            r.ratio,
            r.ao_mrays,
            r.ao_ratio,
            100.0 * r.agree.disagree as f64 / r.agree.rays.max(1) as f64,
            100.0 * r.ao_disagree as f64 / r.ao_rays.max(1) as f64,
            r.agree.mean_rel_t,
            r.agree.max_rel_t,
            r.edges.rays - r.edges.occluded,
            r.edges.leaks,
            r.edges.doubles,
            100.0 * rate(r.acne_eps),
            100.0 * rate(r.acne_offset),
        );
    }
}

fn write_csv(path: &Path, rows: &[Row]) -> Result<(), String> {
    let mut s = String::from("scene,placement,mode,mrays_s,speed_vs_default,ao_mrays_s,ao_speed_vs_default,ao_rays,ao_disagree,rays,hit_miss_disagree,mean_rel_t_error,max_rel_t_error,edge_rays,edge_rays_occluded,leaks,double_hits,spawned,acne_epsilon,acne_offset_ray\n");
    for r in rows {
        s += &format!(
            "{},{},{},{:.4},{:.4},{:.4},{:.4},{},{},{},{},{:e},{:e},{},{},{},{},{},{},{}\n",
            r.scene,
            r.placement,
            r.mode.label(),
            r.mrays,
            r.ratio,
            r.ao_mrays,
            r.ao_ratio,
            r.ao_rays,
            r.ao_disagree,
            r.agree.rays,
            r.agree.disagree,
            r.agree.mean_rel_t,
            r.agree.max_rel_t,
            r.edges.rays,
            r.edges.occluded,
            r.edges.leaks,
            r.edges.doubles,
            r.acne_offset.0,
            r.acne_eps.1,
            r.acne_offset.1,
        );
    }
    rtx_scene::image::write_atomically(path, s.as_bytes())
}

/// Speed against error, one point per mode and placement: the error is the mean relative
/// error of `t` against the f64 mode plus the rate of leaks and double hits on edge rays
/// (the f64 mode, the reference, sits on the floor of the log axis).
fn plot(path: &Path, rows: &[Row]) -> Result<(), String> {
    use plotters::prelude::*;
    const FLOOR: f64 = 1e-12;
    let err = |r: &Row| {
        let edges = (r.edges.rays - r.edges.occluded).max(1) as f64;
        (r.agree.mean_rel_t + (r.edges.leaks + r.edges.doubles) as f64 / edges).max(FLOOR)
    };
    let top = rows.iter().map(|r| r.mrays).fold(1.0, f64::max) * 1.15;
    let right = rows.iter().map(err).fold(1e-6, f64::max) * 10.0;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (800, 520)).into_drawing_area();
        fn e<E: std::fmt::Display>(e: E) -> String {
            e.to_string()
        }
        root.fill(&WHITE).map_err(e)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "rtxc bench --accuracy: speed against error",
                ("sans-serif", 20),
            )
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d((FLOOR / 3.0..right).log_scale(), 0.0..top)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("mean relative error of t vs f64 + (leaks + double hits) per edge ray")
            .x_label_formatter(&|x| format!("{x:.0e}"))
            .y_desc("Mrays/s (primary, closest hit)")
            .draw()
            .map_err(e)?;
        // One series per scene and placement (rows come grouped that way).
        let mut groups: Vec<(&str, &str)> = rows
            .iter()
            .map(|r| (r.scene.as_str(), r.placement.as_str()))
            .collect();
        groups.dedup();
        for (i, &(scene, place)) in groups.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            let pts: Vec<&Row> = rows
                .iter()
                .filter(|r| r.scene == scene && r.placement == place)
                .collect();
            chart
                .draw_series(
                    pts.iter()
                        .map(|r| Circle::new((err(r), r.mrays), 6, color.filled())),
                )
                .map_err(e)?
                .label(format!("{} {}", pts[0].scene, place))
                .legend(move |(x, y)| Circle::new((x, y), 6, color.filled()));
            chart
                .draw_series(pts.iter().map(|r| {
                    Text::new(
                        format!("{} ({} leaks)", r.mode.label(), r.edges.leaks),
                        (err(r), r.mrays),
                        ("sans-serif", 12),
                    )
                }))
                .map_err(e)?;
        }
        chart
            .configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE)
            .draw()
            .map_err(e)?;
        root.present().map_err(e)?;
    }
    rtx_scene::image::write_atomically(path, svg.as_bytes())
}
