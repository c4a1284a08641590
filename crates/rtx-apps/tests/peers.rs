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
