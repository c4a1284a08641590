//! What the host's test files share: the probe module's context and a height-field mesh.

use rtx_host::{Context, TriangleMesh};

/// A context of `probe.rtx`, with its probe entry and miss program.
pub fn context() -> Context {
    let src = include_str!("../probe.rtx");
    let module = rtx_reader::parse_and_verify(src).unwrap_or_else(|e| panic!("{e:?}"));
    let mut ctx = Context::new(module);
    let rg = ctx.program("probe").unwrap();
    ctx.add_entry(rg, None).unwrap();
    let miss = ctx.program("nothing").unwrap();
    ctx.set_miss(0, Some(miss)).unwrap();
    ctx
}

/// An n x n height field z = 0.1 sin(x + phase) + 0.05 cos(0.7 y) over [0, n]^2.
pub fn grid_mesh(n: u32, phase: f32) -> TriangleMesh {
    let mut vertices = Vec::new();
    for y in 0..=n {
        for x in 0..=n {
            let z = 0.1 * (x as f32 + phase).sin() + 0.05 * (y as f32 * 0.7).cos();
            vertices.push([x as f32, y as f32, z]);
        }
    }
    let mut indices = Vec::new();
    for y in 0..n {
        for x in 0..n {
            let i = y * (n + 1) + x;
            indices.push([i, i + 1, i + n + 2]);
            indices.push([i, i + n + 2, i + n + 1]);
        }
    }
    TriangleMesh {
        vertices,
        indices,
        material_indices: None,
        ..Default::default()
    }
}
