//! Scene files: the examples render, a scene reproduces the interpreter's brute-force test
//! host bit for bit, and bad scene files give the errors in tests/bad/*.err (bless with
//! RTXC_TEST_BLESS=1).

mod shared;

use rtx_interp::testing::TestBuffer;
use std::path::Path;

fn manifest(p: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

#[test]
fn figure4_scene_matches_the_brute_force_test_host_bit_for_bit() {
    let mut scene = rtx_scene::load(&manifest("tests/scenes/figure4_tetra.toml")).unwrap();
    let img = scene.render(&Default::default()).unwrap();
    assert_eq!((img.width, img.height), (8, 6));
    let out = scene.output.unwrap().0;
    let mut data = Vec::new();
    for y in 0..6 {
        for x in 0..8 {
            data.push(scene.ctx.buffer_get(out, [x, y, 0]).unwrap());
        }
    }
    let ours = rtx_filetests::interpret::dump_buffer(
        "output_buffer",
        &TestBuffer {
            size: [8, 6, 1],
            data,
        },
    );
    // The same programs through `rtxc run`'s test host (every primitive tested).
    let path = manifest("../../examples/figure4_diffuse.rtx");
    let src = std::fs::read_to_string(&path).unwrap();
    let v = rtx_reader::parse_and_verify(&src).unwrap();
    let reference = rtx_filetests::interpret::run(&v, &src).unwrap();
    for line in ours.lines() {
        assert!(
            reference.contains(line),
            "not in the test host's output:\n{line}\n\nreference:\n{reference}"
        );
    }
    assert_eq!(ours.lines().count(), 6);
}

#[test]
fn the_figure4_example_renders_with_shadows_and_background() {
    let mut scene = rtx_scene::load(&manifest("../../examples/figure4.toml")).unwrap();
    let opts = rtx_scene::RenderOptions {
        size: Some([64, 48]),
        ..Default::default()
    };
    let img = scene.render(&opts).unwrap();
    assert_eq!(img.stats[0].exceptions, 0);
    let px: Vec<[f32; 4]> = img
        .rgba
        .chunks(4)
        .map(|c| [c[0], c[1], c[2], c[3]])
        .collect();
    let white = px.iter().filter(|p| **p == [1.0, 1.0, 1.0, 1.0]).count();
    // Shadowed floor: ambient * the instance's Kd override, exactly.
    let shadow = [0.2f32 * 0.55, 0.2 * 0.7, 0.2 * 0.55, 1.0];
    let shadowed = px.iter().filter(|p| **p == shadow).count();
    let magenta = px.iter().filter(|p| **p == [1.0, 0.0, 1.0, 1.0]).count();
    assert!(white > 500, "background: {white}");
    assert!(shadowed > 20, "shadow: {shadowed}");
    assert_eq!(magenta, 0);
    // Primary rays plus one shadow ray per lit hit.
    assert!(img.stats[0].rays > 64 * 48);
    // PNG and EXR through a temporary file and a rename.
    let dir = std::env::temp_dir().join(format!("rtx-scene-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let exr = dir.join("f4.exr");
    rtx_scene::image::write(&exr, img.width, img.height, &img.rgba, Default::default()).unwrap();
    let (w, h, back) = rtx_scene::image::read_exr(&exr).unwrap();
    assert_eq!((w, h), (64, 48));
    assert_eq!(back, img.rgba);
    let png = dir.join("f4.png");
    rtx_scene::image::write(&png, img.width, img.height, &img.rgba, Default::default()).unwrap();
    assert!(std::fs::metadata(&png).unwrap().len() > 100);
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp."))
        .collect();
    assert!(leftovers.is_empty());
    // A bad extension fails without touching anything.
    assert!(
        rtx_scene::image::write(&dir.join("f4.jpg"), 64, 48, &img.rgba, Default::default())
            .is_err()
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn rendering_is_identical_for_any_thread_count_and_tile_size() {
    let mut scene = rtx_scene::load(&manifest("../../examples/figure4.toml")).unwrap();
    let opts = rtx_scene::RenderOptions {
        size: Some([40, 30]),
        ..Default::default()
    };
    scene.ctx.config.threads = Some(1);
    let a = scene.render(&opts).unwrap().rgba;
    scene.ctx.config.threads = Some(2);
    scene.ctx.config.tile = [7, 3];
    let b = scene.render(&opts).unwrap().rgba;
    assert_eq!(a, b);
}

#[test]
fn the_sibenik_example_renders_when_the_shared_scenes_exist() {
    let p = manifest("../../examples/sibenik.toml");
    if shared::scene_dir("sibenik").is_none() {
        return;
    }
    let mut scene = rtx_scene::load(&p).unwrap();
    let img = scene
        .render(&rtx_scene::RenderOptions {
            size: Some([32, 24]),
            ..Default::default()
        })
        .unwrap();
    let bg = [0.05f32, 0.05, 0.1, 1.0];
    let hit = img.rgba.chunks(4).filter(|p| *p != bg).count();
    assert!(
        hit > 32 * 24 * 9 / 10,
        "inside the cathedral nearly every ray hits: {hit}"
    );
}

#[test]
fn bad_scene_files_give_clear_errors() {
    let bless = std::env::var("RTXC_TEST_BLESS").is_ok();
    let dir = manifest("tests/bad");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 15, "{} bad scene files", files.len());
    let mut failures = Vec::new();
    for f in files {
        let rel = Path::new("tests/bad").join(f.file_name().unwrap());
        // Run from the crate directory so that messages name the file as `tests/bad/...`.
        let got = match std::env::set_current_dir(env!("CARGO_MANIFEST_DIR"))
            .map(|_| rtx_scene::load(&rel))
        {
            Ok(Ok(mut s)) => match s.render(&rtx_scene::RenderOptions {
                size: Some([4, 4]),
                ..Default::default()
            }) {
                Ok(_) => "no error\n".to_string(),
                Err(e) => format!("{e}\n"),
            },
            Ok(Err(e)) => format!("{e}\n"),
            Err(e) => panic!("{e}"),
        };
        let expected_path = f.with_extension("err");
        if bless {
            std::fs::write(&expected_path, &got).unwrap();
            continue;
        }
        let expected = std::fs::read_to_string(&expected_path).unwrap_or_default();
        if got != expected {
            failures.push(format!(
                "{}:\nexpected:\n{expected}\ngot:\n{got}",
                rel.display()
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn ply_meshes_load_in_ascii_and_binary_with_fan_triangulation() {
    let dir = std::env::temp_dir().join(format!("rtx-ply-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let ascii = dir.join("quad.ply");
    std::fs::write(
        &ascii,
        "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n\
         element face 1\nproperty list uchar int vertex_indices\nend_header\n\
         0 0 0\n1 0 0\n1 1 0.5\n0 1 0\n4 0 1 2 3\n",
    )
    .unwrap();
    let m = rtx_scene::mesh::load(&ascii).unwrap();
    assert_eq!(
        m.vertices,
        vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.5],
            [0.0, 1.0, 0.0]
        ]
    );
    assert_eq!(m.indices, vec![[0, 1, 2], [0, 2, 3]]);
    // The same mesh in binary little endian with double coordinates and a uint list.
    let mut bin = b"ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty double x\nproperty double y\nproperty double z\nelement face 1\nproperty list uchar uint vertex_indices\nend_header\n".to_vec();
    for v in &m.vertices {
        for x in v {
            bin.extend((*x as f64).to_le_bytes());
        }
    }
    bin.push(4);
    for i in 0u32..4 {
        bin.extend(i.to_le_bytes());
    }
    let binary = dir.join("quad_bin.ply");
    std::fs::write(&binary, bin).unwrap();
    assert_eq!(rtx_scene::mesh::load(&binary).unwrap(), m);
    // An index past the vertices is named.
    std::fs::write(
        &ascii,
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n\
         element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n1 1 0\n3 0 1 5\n",
    )
    .unwrap();
    let e = rtx_scene::mesh::load(&ascii).unwrap_err();
    assert!(
        e.ends_with("triangle 0 uses vertex [0, 1, 5], but the file has 3 vertices"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn obj_normals_and_texture_coordinates_load_per_vertex() {
    let dir = std::env::temp_dir().join(format!("rtx-obj-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("quad.obj");
    std::fs::write(
        &p,
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvn 0 0 1\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n\
         f 1/1/1 2/2/1 3/3/1 4/4/1\n",
    )
    .unwrap();
    let m = rtx_scene::mesh::load(&p).unwrap();
    assert_eq!(m.indices.len(), 2);
    assert_eq!(m.normals.as_ref().map(|n| n.len()), Some(m.vertices.len()));
    assert!(m.normals.unwrap().iter().all(|n| *n == [0.0, 0.0, 1.0]));
    let uvs = m.uvs.unwrap();
    for (v, uv) in m.vertices.iter().zip(&uvs) {
        assert_eq!([v[0], v[1]], *uv, "uv follows its vertex");
    }
    // Without vn/vt lines there are none.
    std::fs::write(&p, "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\n").unwrap();
    let m = rtx_scene::mesh::load(&p).unwrap();
    assert!(m.normals.is_none() && m.uvs.is_none());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Identical images give identical files, byte for byte, in both formats: sharded renders
/// merged on many machines rely on it. The image is large and noisy so that the EXR writer
/// compresses many blocks in parallel (their completion order once decided the file's).
#[test]
fn identical_images_write_identical_files() {
    let (w, h) = (300u32, 200u32);
    let mut state = 0x9e37_79b9_u32;
    let rgba: Vec<f32> = (0..w * h * 4)
        .map(|i| {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            // Runs of equal pixels and noise, so RLE has work of both kinds.
            if (i / 4) % 7 < 3 {
                0.25
            } else {
                (state % 1000) as f32 / 999.0
            }
        })
        .collect();
    let dir = std::env::temp_dir().join(format!("rtx-scene-det-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for ext in ["exr", "png"] {
        let files: Vec<Vec<u8>> = (0..9)
            .map(|k| {
                let p = dir.join(format!("det{k}.{ext}"));
                rtx_scene::image::write(&p, w, h, &rgba, Default::default()).unwrap();
                std::fs::read(&p).unwrap()
            })
            .collect();
        assert!(
            files.iter().all(|f| *f == files[0]),
            "{ext}: 9 writes of one image gave {} different files",
            files.iter().collect::<std::collections::HashSet<_>>().len()
        );
    }
    let (_, _, back) = rtx_scene::image::read_exr(&dir.join("det0.exr")).unwrap();
    assert_eq!(back, rgba);
    std::fs::remove_dir_all(&dir).unwrap();
}
