//! The interface between the emitted shader and the runner: descriptor bindings, the
//! launch parameter block and the per-index status records. One copy, read by the emitter
//! when it writes the shader and by the runner when it fills and reads the buffers.

/// Binding 0: the launch parameters, u32 words at the offsets below.
pub const BINDING_PARAMS: u32 = 0;
/// Binding 1: the variable blocks of the launch's places, one after another
/// (`rtx_lower::var_slots` gives the layout of each), `block_words` words apiece.
pub const BINDING_VARS: u32 = 1;
/// Binding 2: one [`STATUS_WORDS`]-word record per index of the launch range.
pub const BINDING_STATUS: u32 = 2;
/// Binding 3: the scene's tables (`SCENE_*` below, from `rtx_host::device`).
pub const BINDING_SCENE: u32 = 3;
/// Binding 4: `printf` records: [`DEBUG_USED`] and [`DEBUG_DROPPED`], then records of
/// (site, position in the range, mode << 31 | sequence, word count, the values' words).
pub const BINDING_DEBUG: u32 = 4;
/// Bindings from 5: the module's buffers in declaration order, as packed u32 words.
pub const BINDING_FIRST_BUFFER: u32 = 5;

/// The debug buffer's words used by records so far (atomically bumped).
pub const DEBUG_USED: u32 = 0;
/// Records that did not fit.
pub const DEBUG_DROPPED: u32 = 1;
/// Where records start, and the words of a record before its values.
pub const DEBUG_RECORDS: u32 = 2;
pub const DEBUG_HEADER: u32 = 4;

/// The debug buffer's record capacity in words for a dispatch of `n` invocations: eight
/// per invocation, at least 2^16, at most 2^24 (64 MiB, under lavapipe's largest buffer).
pub fn debug_words(n: u64) -> u32 {
    (n.saturating_mul(8)).clamp(1 << 16, 1 << 24) as u32
}

/// The scene buffer's header: the node count, then the word offset of each table.
pub const SCENE_NODES: u32 = 0;
/// Per node: its GeometryGroup's index, or `NONE`.
pub const SCENE_NODE_GROUP: u32 = 1;
/// Per node: its ray mask.
pub const SCENE_NODE_MASK: u32 = 2;
/// Per group, [`GROUP_WORDS`] words: its root, whether it is a triangle group (8-wide
/// nodes over blocks), and for box nodes the root of the binary tree f64 rays walk.
pub const SCENE_GROUP_ROOT: u32 = 3;
pub const GROUP_WORDS: u32 = 3;
/// The 4-wide box nodes, [`NODE_WORDS`] each (`rtx_bvh::Node4`'s layout).
pub const SCENE_BOX_NODES: u32 = 4;
/// The leaves' primitives: (instance, primitive) pairs.
pub const SCENE_LEAVES: u32 = 5;
/// Per instance: [`INSTANCE_WORDS`] words (`I_*`).
pub const SCENE_INSTANCES: u32 = 6;
/// Material entries: per instance, ray type and slot, (closest hit, place, any hit, place).
pub const SCENE_MATERIALS: u32 = 7;
/// Per ray type: (miss program, place).
pub const SCENE_MISS: u32 = 8;
/// Per variable block and callable (its position among the module's callables): the
/// variable block of the callable called from there.
pub const SCENE_CALL_PLACES: u32 = 9;
/// Triangle groups' 8-wide nodes (`rtx_bvh::Node8`, 64 words each).
pub const SCENE_TRI_NODES: u32 = 10;
/// Blocks of four triangles (`rtx_bvh::TriBlock4`, [`BLOCK_WORDS`] each).
pub const SCENE_TRI_BLOCKS: u32 = 11;
/// Per triangle of the blocks: (instance, primitive).
pub const SCENE_TRI_PRIMS: u32 = 12;
/// Per triangle: material slot, unit geometric normal.
pub const SCENE_TRI_INFO: u32 = 13;
/// Per entry of [`SCENE_LEAVES`]: its triangle in [`SCENE_BOX_TRIS`], or `NONE` for
/// programmable geometry.
pub const SCENE_LEAF_TRI: u32 = 14;
/// Triangles among box-node leaves, [`BOX_TRI_WORDS`] each: the triangle's index in
/// [`SCENE_TRI_PRIMS`] and [`SCENE_TRI_INFO`], then its three vertices (f32 bits).
pub const SCENE_BOX_TRIS: u32 = 15;
pub const BOX_TRI_WORDS: u32 = 10;
/// Per entry of [`SCENE_TRI_PRIMS`], when the module reads `triangle_shading_normal` or
/// `triangle_uv`: [`TRI_ATTR_WORDS`] words, `rtx_host::device::TriAttrs`.
pub const SCENE_TRI_ATTRS: u32 = 16;
pub const TRI_ATTR_WORDS: u32 = 16;
pub const BLOCK_WORDS: u32 = 40;
/// Words of the header.
pub const SCENE_HEADER: u32 = 20;
/// "None" in a table: no group, program or place.
pub const NONE: u32 = u32::MAX;

pub const NODE_WORDS: u32 = 32;
pub const INSTANCE_WORDS: u32 = 6;
/// An instance's ray mask, intersection program and its place, first material entry (an
/// index of entries, each [`MATERIAL_WORDS`] words) and material count.
pub const I_MASK: u32 = 0;
pub const I_ISECT: u32 = 1;
pub const I_ISECT_PLACE: u32 = 2;
pub const I_MATERIALS: u32 = 3;
pub const I_MATERIAL_COUNT: u32 = 4;
pub const MATERIAL_WORDS: u32 = 4;

/// Parameter words: the launch grid (3), the range's offset (3) and size (3).
pub const P_GRID: u32 = 0;
pub const P_OFFSET: u32 = 3;
pub const P_SIZE: u32 = 6;
/// Which program the dispatch runs: [`MODE_RAYGEN`] or [`MODE_EXCEPTION`].
pub const P_MODE: u32 = 9;
/// Block steps each launch index may take (the launch's fuel, saturated to u32).
pub const P_FUEL: u32 = 10;
/// Indices in the range.
pub const P_COUNT: u32 = 11;
/// Invocations per row of the dispatch (a dispatch is at most 65,535 groups wide).
pub const P_ROW: u32 = 12;
/// The debug buffer's record capacity in words ([`debug_words`]).
pub const P_DEBUG_WORDS: u32 = 13;
/// From here, four words per module buffer: its size per dimension, then one unused.
pub const P_BUFFERS: u32 = 16;

/// The places of the entry's programs in the variable blocks; the plan's other places follow.
pub const PLACE_RAYGEN: u32 = 0;
pub const PLACE_EXCEPTION: u32 = 1;

pub const MODE_RAYGEN: u32 = 0;
pub const MODE_EXCEPTION: u32 = 1;

/// A status record: the state, the exception code, its three detail words, and the rays
/// the index traced.
pub const STATUS_WORDS: u32 = 6;
/// The index ran to its end.
pub const STATE_DONE: u32 = 0;
/// The index raised an exception (code and detail follow).
pub const STATE_EXCEPTION: u32 = 1;
/// The index ran out of fuel.
pub const STATE_OUT_OF_FUEL: u32 = 2;
/// A trace reached what the backend does not traverse yet (detail: the node, and the
/// reason's `WHY_*` code).
pub const STATE_UNSUPPORTED: u32 = 3;
/// A trace named a node that does not exist (detail: the node).
pub const STATE_NO_NODE: u32 = 4;
/// The traversal stack of a trace overflowed (a structure deeper than it holds).
pub const STATE_STACK_FULL: u32 = 5;
pub const WHY_NOT_A_GROUP: u32 = 1;

/// Entries of a trace's traversal stack.
pub const TRAVERSAL_STACK: u32 = 192;

/// A bounds shader's record per primitive: state, code, detail (3), whether it reported,
/// the box's low and high corners.
pub const BOUNDS_WORDS: u32 = 12;

/// Invocations per workgroup (`LocalSize`).
pub const WORKGROUP: u32 = 64;

/// The number of parameter words for a module with `buffers` buffers.
pub fn param_words(buffers: usize) -> usize {
    (P_BUFFERS as usize) + 4 * buffers
}

/// The bindings of a shader, for `rtxc` to print: what the runner fills each with.
pub fn describe(s: &crate::Shader) -> String {
    let mut parts = vec![
        format!("{BINDING_PARAMS} parameters"),
        format!(
            "{BINDING_VARS} variable blocks ({} words each)",
            s.block_words
        ),
        format!("{BINDING_STATUS} status records ({STATUS_WORDS} words per index)"),
        format!("{BINDING_SCENE} scene tables"),
        format!("{BINDING_DEBUG} printf records"),
    ];
    for (i, name) in s.buffers.iter().enumerate() {
        parts.push(format!(
            "{} buffer `{name}`",
            BINDING_FIRST_BUFFER + i as u32
        ));
    }
    parts.join(", ")
}
