//! The applications against their oracles: the AO programs on the JIT against the
//! hand-written renderer of the same rays, and the query program against fixed-function
//! queries.

use rtx_interp::Launch;
// The test helpers of the scene crate, which these tests share.
#[path = "../../rtx-scene/tests/shared/mod.rs"]
mod shared;

use std::path::{Path, PathBuf};

fn manifest(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// The Table 1 workload: the AO programs on the interpreter and on the JIT (every
/// schedule) and the hand-written Rust renderer give the same image bit for bit.
fn ao_agrees(mesh: rtx_host::TriangleMesh, cam: &rtx_scene::Camera, size: [u32; 2]) {
    let mut s =
        rtx_apps::ao::scene(mesh, cam, size[0], size[1], 4, rtx_host::BuildQuality::Sah).unwrap();
    let (hand, rays) = rtx_apps::ao::handwritten(&s).unwrap();
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert!(hand.iter().any(|&x| x > 0.0) && hand.iter().any(|&x| x < 1.0));
    let stats = s.ctx.launch(0, &size).unwrap();
    assert_eq!(stats.rays, rays);
    assert!(
        bits(&rtx_apps::ao::image(&s)) == bits(&hand),
        "the interpreter differs from the hand-written renderer"
    );
    use rtx_jit::Schedule as S;
    for schedule in [S::Recursive, S::LaneGroups, S::Regroup { tile: 64 }] {
        s.ctx.buffer(s.out).map_mut().fill(0);
        let opts = rtx_jit::LaunchOptions { schedule };
        let (stats, report) =
            rtx_jit::launch_opts(&mut s.ctx, 0, &size, &rtx_jit::Cache::new(), &opts).unwrap();
        assert_eq!(stats.rays, rays, "{schedule:?}");
        // Every schedule traces its waiting lanes' coherent rays as packets of eight: the
        // primary rays of a lane group, and the occlusion rays (an any-hit query with no
        // hooks) of the lanes whose closest hit programs suspended together.
        assert!(
            report.sched.packet_traversals * 8 * 2 > rays,
            "{schedule:?}: {} packets for {rays} rays",
            report.sched.packet_traversals
        );
        assert!(
            bits(&rtx_apps::ao::image(&s)) == bits(&hand),
            "{schedule:?}: the JIT differs from the hand-written renderer"
        );
    }
}

#[test]
fn ao_programs_match_the_hand_written_renderer() {
    let mesh = rtx_scene::mesh::load(&manifest("../../examples/meshes/icosphere.obj")).unwrap();
    let cam = rtx_scene::Camera {
        eye: [0.3, 0.8, -3.0],
        look_at: [0.0, 0.0, 0.0],
        up: [0.0, 1.0, 0.0],
        fov_y_deg: 45.0,
    };
    ao_agrees(mesh, &cam, [40, 30]);
    let Some(dir) = shared::scene_dir("cornell_box") else {
        return;
    };
    let obj = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|x| x == "obj"))
        .unwrap();
    let mesh = rtx_scene::mesh::load(&obj).unwrap();
    let cam = rtx_scene::read_camera(&dir.join("camera.json")).unwrap();
    ao_agrees(mesh, &cam, [64, 48]);
}

/// `rtxc trace`'s built-in ray program on the JIT answers exactly what the host's
/// fixed-function queries answer, for closest and any hits.
#[test]
fn the_query_program_answers_like_fixed_function_queries() {
    let mesh = rtx_scene::mesh::load(&manifest("../../examples/meshes/icosphere.obj")).unwrap();
    let cam = rtx_scene::Camera {
        eye: [0.2, 0.4, -2.5],
        look_at: [0.0, 0.0, 0.0],
        up: [0.0, 1.0, 0.0],
        fov_y_deg: 50.0,
    };
    let mut rays = rtx_apps::rays::primary_rays(&cam, 37, 23);
    // Short rays for the any queries: some stop before the sphere.
    for (k, r) in rays.iter_mut().enumerate() {
        r.tmax = if k % 3 == 0 { 1.5 } else { f64::INFINITY };
    }
    let mut q = rtx_apps::query::QueryScene::new(mesh, rtx_host::BuildQuality::Sah).unwrap();
    for (any, packets) in [(false, true), (true, true), (false, false), (true, false)] {
        q.ctx.config.packets = packets;
        q.set_rays(&rays, any).unwrap();
        let (_, report) = rtx_jit::launch(&mut q.ctx, 0, &[rays.len() as u32]).unwrap();
        // The lane groups' rays are coherent: most go as packets, unless packets are off.
        let groups = rays.len().div_ceil(8) as u64;
        if packets {
            assert!(report.sched.packet_traversals * 2 > groups, "{report:?}");
        } else {
            assert_eq!(report.sched.packet_traversals, 0);
        }
        let jit = (q.closest(rays.len()), q.occluded(rays.len()));
        // The interpreter (single rays through the same host traversal) answers alike.
        rtx_interp::Launch::launch(&mut q.ctx, 0, &[rays.len() as u32]).unwrap();
        assert_eq!((q.closest(rays.len()), q.occluded(rays.len())), jit);
        q.ctx.config.packets = !packets;
        assert_eq!(
            q.ctx.query_batch(q.root, &rays, any).unwrap(),
            {
                q.ctx.config.packets = packets;
                q.ctx.query_batch(q.root, &rays, any).unwrap()
            },
            "host queries in packets and single rays"
        );
        let want = q.ctx.query_batch(q.root, &rays, any).unwrap();
        if any {
            let got = q.occluded(rays.len());
            let want: Vec<bool> = want.iter().map(|h| h.is_some()).collect();
            assert_eq!(got, want);
            assert!(got.iter().any(|&o| o) && got.iter().any(|&o| !o));
        } else {
            let got = q.closest(rays.len());
            let want: Vec<Option<(f32, i32)>> = want
                .iter()
                .map(|h| h.map(|h| (h.t as f32, h.primitive as i32)))
                .collect();
            assert_eq!(got, want);
        }
    }
}
