//! Comments kept through a parse: each attached to the entity it belongs to, so that the
//! printer writes them back.

use super::*;

/// Attaches each comment to the entity after it (own-line comments) or the entity on its
/// line (end-of-line comments), so that printing keeps them all.
pub(super) fn attach_comments(
    m: &mut Module,
    ends: &[u32],
    comments: Vec<crate::lexer::Comment>,
    len: usize,
) {
    let mut anchors: Vec<(u32, Anchor)> = Vec::new();
    let idx = |i: usize| i as u32;
    anchors.extend(
        m.structs
            .iter()
            .enumerate()
            .map(|(i, d)| (d.span.start, Anchor::Struct(idx(i)))),
    );
    anchors.extend(
        m.ray_types
            .iter()
            .enumerate()
            .map(|(i, d)| (d.span.start, Anchor::RayType(idx(i)))),
    );
    anchors.extend(
        m.variables
            .iter()
            .enumerate()
            .map(|(i, d)| (d.span.start, Anchor::Var(idx(i)))),
    );
    anchors.extend(
        m.buffers
            .iter()
            .enumerate()
            .map(|(i, d)| (d.span.start, Anchor::Buffer(idx(i)))),
    );
    anchors.extend(
        m.textures
            .iter()
            .enumerate()
            .map(|(i, d)| (d.span.start, Anchor::Texture(idx(i)))),
    );
    anchors.extend(
        m.attributes
            .iter()
            .enumerate()
            .map(|(i, d)| (d.span.start, Anchor::Attr(idx(i)))),
    );
    for (pi, p) in m.programs.iter().enumerate() {
        let pi = idx(pi);
        anchors.push((p.span.start, Anchor::Program(pi)));
        for (ri, r) in p.regs.iter().enumerate() {
            if !p.params.contains(&Reg::new(ri)) {
                anchors.push((r.span.start, Anchor::Reg(pi, idx(ri))));
            }
        }
        for (bi, b) in p.blocks.iter().enumerate() {
            anchors.push((b.span.start, Anchor::Block(pi, idx(bi))));
            for (ii, inst) in b.insts.iter().enumerate() {
                anchors.push((inst.span.start, Anchor::Inst(pi, idx(bi), idx(ii))));
            }
        }
        if let Some(e) = ends.get(pi as usize) {
            anchors.push((*e, Anchor::ProgramEnd(pi)));
        }
    }
    anchors.push((len as u32 + 1, Anchor::ModuleEnd));
    anchors.sort();
    let prints_trailing = |a: &Anchor| {
        matches!(
            a,
            Anchor::Inst(..)
                | Anchor::Block(..)
                | Anchor::Reg(..)
                | Anchor::Program(_)
                | Anchor::RayType(_)
                | Anchor::Var(_)
                | Anchor::Buffer(_)
                | Anchor::Texture(_)
                | Anchor::Attr(_)
        )
    };
    for c in comments {
        let next = anchors.partition_point(|(pos, _)| *pos <= c.start);
        if !c.own_line && next > 0 {
            let prev = anchors[next - 1].1;
            if prints_trailing(&prev) && !m.comments.trailing.contains_key(&prev) {
                m.comments.trailing.insert(prev, c.text);
                continue;
            }
        }
        let a = anchors[next.min(anchors.len() - 1)].1;
        m.comments.leading.entry(a).or_default().push(c.text);
    }
}
