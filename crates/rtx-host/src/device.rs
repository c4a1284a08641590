//! The scene as flat tables for a device backend (the SPIR-V executor): what a walk of
//! `traverse.rs` reads for a GeometryGroup, in arrays a shader indexes. The structures are
//! the built ones (the 4-wide nodes f32 rays traverse, the leaves' primitive order) and the
//! bindings are the walk's own ([`WalkCx`]), so a device traverses what the CPU traverses.
//!
//! Covered so far: GeometryGroups (with no Transform, Group or Selector above the primitives
//! a trace reaches) built with a tree: of triangles alone (the triangle BVH: 8-wide nodes
//! over blocks of four triangles), or with programmable geometry (4-wide box nodes, whose
//! triangle leaves carry their vertices, and the binary tree that f64 rays walk). Anything else is an error naming the node or
//! structure, not a silent difference.

use crate::context::*;
use crate::traverse::WalkCx;
use crate::HostError;
use rtx_bvh::node::{Node4, Node8, EMPTY_SLOT};
use rtx_bvh::TriBlock4;
use rtx_core::traversal::MaterialBinding;
use rtx_core::Scope;
use rtx_ir::ProgId;

/// `DeviceScene::node_group` of a node that is not a GeometryGroup.
pub const NOT_A_GROUP: u32 = u32::MAX;

/// `DeviceScene::leaf_tri` of a leaf primitive that is not a triangle.
pub const NO_TRIANGLE: u32 = u32::MAX;

/// The GeometryGroups of a context, flattened.
pub struct DeviceScene {
    /// Per node handle: its GeometryGroup's index in `groups`, or [`NOT_A_GROUP`].
    pub node_group: Vec<u32>,
    pub groups: Vec<DeviceGroup>,
    /// Every group's 4-wide nodes, one list after another. An inner slot's child is an
    /// index into this list, a leaf slot's (count > 0) an index into `leaf_prims`.
    pub box_nodes: Vec<Node4>,
    /// The leaves' primitives in traversal order: (instance handle, primitive).
    pub leaf_prims: Vec<[u32; 2]>,
    /// Per entry of `leaf_prims`: for a triangle of a mesh, its index in `box_tris`;
    /// [`NO_TRIANGLE`] for programmable geometry (or a primitive past its mesh's end).
    pub leaf_tri: Vec<u32>,
    /// The triangles of box-node leaves: their index in `tri_prims` (and `tri_info`), then
    /// their three vertices as f32 bits.
    pub box_tris: Vec<[u32; 10]>,
    /// Per instance handle.
    pub instances: Vec<DeviceInstance>,
    /// Every triangle group's 8-wide nodes (a leaf slot's child indexes `tri_blocks`).
    pub tri_nodes: Vec<Node8>,
    /// Blocks of four triangles; a lane's primitive indexes `tri_prims` (empty lanes
    /// `EMPTY_LANE`).
    pub tri_blocks: Vec<TriBlock4>,
    /// Per triangle of the blocks: (instance handle, triangle).
    pub tri_prims: Vec<[u32; 2]>,
    /// Per triangle of `tri_prims`: its material slot and its unit geometric normal
    /// (`triangle_normal`) as f32 bits.
    pub tri_info: Vec<[u32; 4]>,
    /// Per triangle of `tri_prims`, when the module declares `triangle_shading_normal` or
    /// `triangle_uv` (else empty): what they interpolate, [`TriAttrs`].
    pub tri_attrs: Vec<TriAttrs>,
}

/// A triangle's vertex normals and texture coordinates as f32 bits: word 0 says which the
/// mesh has ([`HAS_NORMALS`], [`HAS_UVS`]), then the three normals, then the three uvs.
pub type TriAttrs = [u32; 16];
pub const HAS_NORMALS: u32 = 1;
pub const HAS_UVS: u32 = 2;

/// A mesh's triangle as the device tables hold it.
#[derive(Clone, Copy)]
struct MeshTriangle {
    vertices: [[f32; 3]; 3],
    /// `DeviceScene::tri_info`'s record: material slot, then `triangle_normal`.
    info: [u32; 4],
    attrs: TriAttrs,
}

/// One GeometryGroup: the root of its nodes in `DeviceScene::box_nodes`, or (`triangles`)
/// in `DeviceScene::tri_nodes`.
pub struct DeviceGroup {
    pub node: u32,
    pub root: u32,
    pub triangles: bool,
    /// For box nodes: the root of the binary tree that f64 rays walk (`Bvh::binary_nodes`),
    /// in `DeviceScene::box_nodes` as 4-wide nodes whose slots 0 and 1 are a binary node's
    /// children (the root's only slot is the tree's root); [`NOT_A_GROUP`] for triangles.
    pub binary_root: u32,
}

/// One geometry instance as a trace sees it.
pub struct DeviceInstance {
    pub ray_mask: u32,
    pub geometry: u32,
    /// The intersection program of programmable geometry (`None`: triangles).
    pub intersection: Option<ProgId>,
    /// The intersection program's scope (the instance and its geometry).
    pub scope: Scope,
    /// Per ray type, each material slot's programs.
    pub materials: Vec<Vec<MaterialBinding>>,
}

impl Context {
    /// The scene's GeometryGroups as flat tables (see the module comment). The structures
    /// must be built (a launch builds them before its executor runs).
    pub fn device_scene(&self) -> Result<DeviceScene, HostError> {
        let walk = WalkCx::new(self);
        let mut s = DeviceScene {
            node_group: vec![NOT_A_GROUP; self.nodes.len()],
            groups: Vec::new(),
            box_nodes: Vec::new(),
            leaf_prims: Vec::new(),
            leaf_tri: Vec::new(),
            box_tris: Vec::new(),
            instances: Vec::new(),
            tri_nodes: Vec::new(),
            tri_blocks: Vec::new(),
            tri_prims: Vec::new(),
            tri_info: Vec::new(),
            tri_attrs: Vec::new(),
        };
        let m = self.module();
        let attrs = ["triangle_shading_normal", "triangle_uv"]
            .iter()
            .any(|a| m.find_attr(a).is_some());
        for (k, inst) in self.instances.iter().enumerate() {
            let geo = &self.geometries[inst.geometry.index()];
            let intersection = match &geo.kind {
                GeometryKind::Programmable { intersection, .. } => Some(*intersection),
                GeometryKind::Triangles(_) => None,
            };
            s.instances.push(DeviceInstance {
                ray_mask: inst.ray_mask,
                geometry: inst.geometry.0,
                intersection,
                scope: Scope {
                    geometry_instance: Some(k as u32),
                    geometry: Some(inst.geometry.0),
                    material: None,
                    node: None,
                },
                materials: (0..self.miss.len() as u32)
                    .map(|rt| walk.materials_of(InstanceHandle(k as u32), rt).to_vec())
                    .collect(),
            });
        }
        for (n, node) in self.nodes.iter().enumerate() {
            let NodeKind::GeometryGroup { children, accel } = &node.kind else {
                continue;
            };
            let acc = &self.accels[accel.index()];
            let Some(bvh) = acc.built.as_ref() else {
                return Err(HostError::new(format!(
                    "the acceleration structure of node `{}` is not built",
                    node.name
                )));
            };
            if let Some(tris) = bvh.triangles() {
                // Triangles only: the blocks' lanes index the group's primitive table.
                let (first_node, first_block, first_prim) = (
                    s.tri_nodes.len() as u32,
                    s.tri_blocks.len() as u32,
                    s.tri_prims.len() as u32,
                );
                for w in &tris.nodes {
                    let mut w = *w;
                    for k in 0..8 {
                        if w.child[k] == EMPTY_SLOT {
                            continue;
                        }
                        w.child[k] += if w.count[k] > 0 {
                            first_block
                        } else {
                            first_node
                        };
                    }
                    s.tri_nodes.push(w);
                }
                for b in &tris.blocks {
                    let mut b = *b;
                    for p in b.prim.iter_mut().filter(|p| **p != rtx_bvh::EMPTY_LANE) {
                        *p += first_prim;
                    }
                    s.tri_blocks.push(b);
                }
                for &(slot, prim) in &acc.prims {
                    let inst = children.get(slot as usize).map_or(u32::MAX, |h| h.0);
                    let t = self.mesh_triangle(children, slot, prim);
                    s.tri_prims.push([inst, prim]);
                    s.tri_info.push(t.map_or([0; 4], |t| t.info));
                    if attrs {
                        s.tri_attrs.push(t.map_or([0; 16], |t| t.attrs));
                    }
                }
                s.node_group[n] = s.groups.len() as u32;
                s.groups.push(DeviceGroup {
                    node: n as u32,
                    root: first_node,
                    triangles: true,
                    binary_root: NOT_A_GROUP,
                });
                continue;
            }
            let (Some(wide), Some(order)) = (bvh.wide_nodes(), bvh.leaf_order()) else {
                return Err(HostError::new(format!(
                    "the device backend traverses 4-wide box nodes, and node `{}` has {} \
                     (quality `{}`)",
                    node.name,
                    if bvh.triangles().is_some() {
                        "a triangle BVH"
                    } else {
                        "no tree"
                    },
                    acc.quality.name()
                )));
            };
            let (first_node, first_leaf) = (s.box_nodes.len() as u32, s.leaf_prims.len() as u32);
            for w in wide {
                let mut w = *w;
                for k in 0..4 {
                    if w.child[k] == EMPTY_SLOT {
                        continue;
                    }
                    w.child[k] += if w.count[k] > 0 {
                        first_leaf
                    } else {
                        first_node
                    };
                }
                s.box_nodes.push(w);
            }
            for &p in order {
                let (slot, prim) = acc.prims[p as usize];
                // A slot past the children is never a hit (`GroupCx::instance`).
                let inst = children.get(slot as usize).map_or(u32::MAX, |h| h.0);
                s.leaf_prims.push([inst, prim]);
                // A triangle among programmable primitives: its vertices, for the walk's
                // triangle test, and its hit's record as a triangle group keeps it.
                match self.mesh_triangle(children, slot, prim) {
                    Some(t) => {
                        s.leaf_tri.push(s.box_tris.len() as u32);
                        let mut rec = [0u32; 10];
                        rec[0] = s.tri_prims.len() as u32;
                        for (k, x) in t.vertices.iter().flatten().enumerate() {
                            rec[1 + k] = x.to_bits();
                        }
                        s.box_tris.push(rec);
                        s.tri_prims.push([inst, prim]);
                        s.tri_info.push(t.info);
                        if attrs {
                            s.tri_attrs.push(t.attrs);
                        }
                    }
                    None => s.leaf_tri.push(NO_TRIANGLE),
                }
            }
            let binary_root = match bvh.binary_nodes() {
                Some(b) => binary_as_wide(b, first_leaf, &mut s.box_nodes),
                None => NOT_A_GROUP,
            };
            s.node_group[n] = s.groups.len() as u32;
            s.groups.push(DeviceGroup {
                node: n as u32,
                root: first_node,
                triangles: false,
                binary_root,
            });
        }
        Ok(s)
    }
}

/// Appends binary tree `b` to `out` as 4-wide nodes (a binary node's children in slots 0
/// and 1, left first; a leaf slot's child `first_leaf` plus the leaf's first index), under a
/// root whose one slot holds the tree's root box; returns that root's index. A worklist,
/// not recursion: a degenerate tree may be deep.
fn binary_as_wide(b: &obvhs::bvh2::Bvh2, first_leaf: u32, out: &mut Vec<Node4>) -> u32 {
    let root = out.len() as u32;
    out.push(Node4::EMPTY);
    let mut work = vec![(root, 0usize, 0u32)];
    while let Some((at, slot, n)) = work.pop() {
        let node = &b.nodes[n as usize];
        let (child, count) = if node.is_leaf() {
            (first_leaf + node.first_index, node.prim_count)
        } else {
            let inner = out.len() as u32;
            out.push(Node4::EMPTY);
            work.push((inner, 1, node.first_index + 1));
            work.push((inner, 0, node.first_index));
            (inner, 0)
        };
        out[at as usize].set(slot, node.aabb(), child, count);
    }
    root
}

impl Context {
    /// Triangle `prim` of the mesh of child `slot` of a GeometryGroup, or `None` when the
    /// child is missing, not a mesh, or has no such triangle.
    fn mesh_triangle(
        &self,
        children: &[InstanceHandle],
        slot: u32,
        prim: u32,
    ) -> Option<MeshTriangle> {
        let h = children.get(slot as usize)?;
        let geo = &self.geometries[self.instances[h.index()].geometry.index()];
        let GeometryKind::Triangles(mesh) = &geo.kind else {
            return None;
        };
        let tri = *mesh.indices.get(prim as usize)?;
        let mut info = [0u32; 4];
        info[0] = mesh.material(prim);
        let n = crate::traverse::triangle_normal(mesh, prim);
        info[1..].copy_from_slice(&n.map(f32::to_bits));
        let mut attrs = [0u32; 16];
        if let Some(ns) = &mesh.normals {
            attrs[0] |= HAS_NORMALS;
            for (k, x) in tri.iter().flat_map(|&i| ns[i as usize]).enumerate() {
                attrs[1 + k] = x.to_bits();
            }
        }
        if let Some(uvs) = &mesh.uvs {
            attrs[0] |= HAS_UVS;
            for (k, x) in tri.iter().flat_map(|&i| uvs[i as usize]).enumerate() {
                attrs[10 + k] = x.to_bits();
            }
        }
        Some(MeshTriangle {
            vertices: tri.map(|i| mesh.vertices[i as usize]),
            info,
            attrs,
        })
    }
}
