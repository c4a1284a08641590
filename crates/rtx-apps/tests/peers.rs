//! The same primary rays as `../shared/peers` (its camera convention, 1024x768) hit exactly as
//! many triangles as Embree 4 and Mitsuba 3 did on this machine (`../shared/peers/README.md`).
//! Skips with a message when ../shared is absent, and fails in CI, which has it.

// The test helpers of the scene crate, which these tests share.
#[path = "../../rtx-scene/tests/shared/mod.rs"]
mod shared;

use rtx_host::*;

fn hits(scene: &str, obj: &str) -> Option<usize> {
    let dir = shared::scene_dir(scene)?;
    let mesh = rtx_scene::mesh::load(&dir.join(obj)).unwrap();
    let cam = rtx_scene::read_camera(&dir.join("camera.json")).unwrap();
    let rays = rtx_apps::rays::primary_rays(&cam, 1024, 768);
    let mut ctx = Context::new(rtx_reader::parse_and_verify("").unwrap());
    let g = ctx.create_triangles(scene, mesh).unwrap();
    let i = ctx.create_instance(scene, g, vec![]).unwrap();
    let a = ctx.create_acceleration(BuildQuality::Sah);
    let gg = ctx.create_geometry_group(scene, vec![i], a).unwrap();
    ctx.build().unwrap();
    let h = ctx.query_batch(gg, &rays, false).unwrap();
    Some(h.iter().filter(|x| x.is_some()).count())
}

#[test]
fn primary_hits_equal_embree_and_mitsuba_on_bunny() {
    if let Some(n) = hits("bunny", "bunny.obj") {
        assert_eq!(n, 219_779);
    }
}

#[test]
fn primary_hits_equal_embree_and_mitsuba_on_sibenik() {
    if let Some(n) = hits("sibenik", "sibenik.obj") {
        assert_eq!(n, 786_422);
    }
}

#[test]
fn primary_hits_equal_embree_and_mitsuba_on_cornell_box() {
    if let Some(n) = hits("cornell_box", "cornell_box.obj") {
        assert_eq!(n, 550_163);
    }
}

#[test]
fn primary_hits_equal_embree_and_mitsuba_on_dragon() {
    if let Some(n) = hits("dragon", "dragon.obj") {
        assert_eq!(n, 204_866);
    }
}

#[test]
fn primary_hits_equal_embree_and_mitsuba_on_sponza() {
    if let Some(n) = hits("sponza", "sponza.obj") {
        assert_eq!(n, 769_378);
    }
}

#[test]
fn primary_hits_equal_embree_and_mitsuba_on_conference() {
    if let Some(n) = hits("conference", "conference.obj") {
        assert_eq!(n, 786_432);
    }
}

/// The AO program (`examples/ao.rtx`, on the JIT) with the peers' AO convention (4
/// cosine-weighted rays per primary hit, offset 1e-4 and reach 0.1 of the diagonal) over
/// `scene`: its occluded fraction of AO rays against Embree 4's on its own random rays, in
/// standard errors of the difference. Every AO ray is a Bernoulli trial, so the standard
/// error of each fraction is at most 0.5 / sqrt(rays).
fn ao_against_embree(scene: &str, obj: &str, hits: u64, embree_occluded: u64) -> Option<f64> {
    let dir = shared::scene_dir(scene)?;
    let mesh = rtx_scene::mesh::load(&dir.join(obj)).unwrap();
    let cam = rtx_scene::read_camera(&dir.join("camera.json")).unwrap();
    let (w, h, samples) = (1024u32, 768u32, 4u64);
    let mut s = rtx_apps::ao::scene(mesh, &cam, w, h, samples as u32, BuildQuality::Sah).unwrap();
    rtx_jit::launch(&mut s.ctx, 0, &[w, h]).unwrap();
    let img = rtx_apps::ao::image(&s);
    // A miss writes 0, as does a hit whose rays are all occluded: count the misses out.
    let misses = (w * h) as u64 - hits;
    let dark: f64 = img.iter().map(|&v| 1.0 - v as f64).sum();
    let rays = (hits * samples) as f64;
    let ours = (dark - misses as f64) * samples as f64 / rays;
    let theirs = embree_occluded as f64 / rays;
    let se = 0.5 / rays.sqrt() * 2f64.sqrt();
    eprintln!(
        "{scene}: occluded {ours:.5} (rtx) against {theirs:.5} (Embree 4), {:.2} standard errors",
        (ours - theirs) / se
    );
    Some((ours - theirs) / se)
}

/// Against `../shared/peers/results/2026-12-12/run3_2cores/*.embree.json`.
#[test]
fn ao_programs_occlude_as_often_as_embree() {
    for (scene, obj, hits, occluded) in [
        ("sibenik", "sibenik.obj", 786_422, 891_188),
        ("cornell_box", "cornell_box.obj", 550_163, 265_122),
    ] {
        if let Some(z) = ao_against_embree(scene, obj, hits, occluded) {
            assert!(
                z.abs() < 5.0,
                "{scene}: {z} standard errors from Embree's occluded fraction"
            );
        }
    }
}
