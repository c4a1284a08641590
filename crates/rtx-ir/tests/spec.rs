//! `ir-spec/instructions.md` is generated from the opcode table (plus one example per
//! instruction below) and must match it: the table is the single source of truth.
//! Run with RTXC_TEST_BLESS=1 to regenerate the file after changing the table.

use rtx_ir::opcodes::*;
use rtx_ir::{Opcode, ProgramKind};

const EXAMPLES: &[(&str, &str)] = &[
    ("bra", "bra loop"),
    ("cbr", "cbr %p, then, else"),
    ("ret", "ret            ; or, in a callable: ret.f32 %x"),
    ("mov", "%i = mov.i32 0"),
    ("zero", "%payload = zero.Payload"),
    ("select", "%c = select.f32x3 %p, %a, %b"),
    ("add", "%i = add.i32 %i, 1"),
    ("sub", "%d = sub.f32x3 %a, %b"),
    ("mul", "%v = mul.f32x3 %v, <2.0, 2.0, 2.0>"),
    ("div", "%q = div.f32 1.0, %det"),
    ("rem", "%r = rem.u32 %i, 3"),
    ("neg", "%n = neg.f32x3 %n"),
    ("abs", "%a = abs.f32 %det"),
    ("min", "%lo = min.f32x3 %p0, %p1"),
    ("max", "%x = max.f32 %ndl, 0.0"),
    ("fma", "%r = fma.f32 %a, %b, %c"),
    ("and", "%m = and.u32 %bits, 0xff"),
    ("or", "%bad = or.pred %bad, %bad2"),
    ("xor", "%h = xor.u32 %h, %k"),
    ("not", "%q = not.pred %p"),
    ("shl", "%h = shl.u32 %h, 5"),
    ("shr", "%h = shr.u32 %h, 27"),
    ("eq", "%p = eq.u32 %i, 2"),
    ("ne", "%p = ne.i32 %i, %iend"),
    ("lt", "%p = lt.f32 %disc, 0.0"),
    ("le", "%p = le.f32 %t, %tmax"),
    ("gt", "%p = gt.f32 %u, 1.0"),
    ("ge", "%p = ge.u32 %i, %n"),
    ("cvt", "%f = cvt.f32x2.u32x2 %idx"),
    ("bitcast", "%bits = bitcast.u32.f32 %x"),
    ("sqrt", "%s = sqrt.f32 %disc"),
    ("rsqrt", "%r = rsqrt.f32 %len2"),
    ("sin", "%s = sin.f32 %phi"),
    ("cos", "%c = cos.f32 %phi"),
    ("exp", "%e = exp.f32 %x"),
    ("log", "%l = log.f32 %x"),
    ("pow", "%s = pow.f32 %ndh, %shininess"),
    ("floor", "%f = floor.f32x2 %uv"),
    ("ceil", "%c = ceil.f32 %x"),
    ("dot", "%ndl = dot.f32x3 %n, %l"),
    ("cross", "%n = cross.f32x3 %e1, %e2"),
    (
        "offset_ray",
        "%o = offset_ray.f32x3 %p, %n   ; then trace from %o with tmin 0",
    ),
    ("length", "%dist = length.f32x3 %l"),
    ("normalize", "%dir = normalize.f32x3 %dir"),
    ("extract", "%x = extract.f32x2 %d, 0"),
    ("insert", "%v = insert.f32x3 %v, 1, %y"),
    ("swizzle", "%center = swizzle.f32x4 %s, xyz"),
    ("vec", "%color = vec.f32x4 %r, %g, %b, 1.0"),
    ("splat", "%s = splat.f32x3 %t"),
    ("getfield", "%r = getfield.Payload %payload, result"),
    ("setfield", "%p = setfield.Payload %p, depth, 1"),
    ("ld.buf", "%s = ld.buf.f32x4 spheres, %prim"),
    ("st.buf", "st.buf.f32x4 output_buffer, %idx, %color"),
    ("buf.size", "%n = buf.size.u32x2 output_buffer"),
    ("atom.add", "%old = atom.add.u32 counter, 0, 1"),
    ("atom.min", "%old = atom.min.i32 depth, %i, %d"),
    ("atom.max", "%old = atom.max.u32 hist, %bin, %v"),
    ("atom.exch", "%old = atom.exch.f32 slot, %i, %v"),
    ("atom.cas", "%old = atom.cas.u32 lock, 0, 0, 1"),
    ("tex", "%c = tex.f32x4 envmap, %uv"),
    ("cont.save", "cont.save.i32 0, %i"),
    ("cont.restore", "%i = cont.restore.i32 0"),
    ("ld.var", "%eye = ld.var.f32x3 eye"),
    ("ld.scoped", "%kd = ld.scoped.f32x3 Kd, instance.material"),
    ("ld.attr", "%n = ld.attr.f32x3 shading_normal"),
    ("st.attr", "st.attr.f32x3 shading_normal, %n"),
    ("ld.payload", "%d = ld.payload.u32 depth"),
    ("st.payload", "st.payload.f32x3 result, %color"),
    ("sreg", "%idx = sreg.u32x2 launch_index"),
    ("xform", "%nw = xform.f32x3 normal_to_world, %n"),
    (
        "trace",
        "trace.f32 %top, %eye, %dir, radiance, %eps, inf, %payload",
    ),
    (
        "potential_intersection",
        "%ok = potential_intersection.f32 %t",
    ),
    ("report_intersection", "%ok = report_intersection 0"),
    ("ignore_intersection", "ignore_intersection"),
    ("terminate_ray", "terminate_ray"),
    ("throw", "throw 1100"),
    ("printf", "printf \"exception {} at {}\", %code, %idx"),
    ("visit", "visit %child"),
    ("report_bounds", "report_bounds.f32 %lo, %hi"),
    ("call", "%c = call.f32x3 @shade, %n, %l"),
    (
        "call.indirect",
        "%c = call.indirect.f32x3 %id, @shade, %n, %l",
    ),
];

fn class(c: TypeClass) -> &'static str {
    match c {
        TypeClass::None => "none",
        TypeClass::OptAny => "optional, any type",
        TypeClass::Any => "any type",
        TypeClass::Num => "integer or float, scalar or vector",
        TypeClass::SignedNum => "signed integer or float, scalar or vector",
        TypeClass::Int => "integer, scalar or vector",
        TypeClass::IntOrPred => "integer or pred, scalar or vector",
        TypeClass::Float => "float, scalar or vector",
        TypeClass::FloatVec => "float vector",
        TypeClass::Float3 => "f32x3 or f64x3",
        TypeClass::Vector => "any vector",
        TypeClass::Scalar => "any scalar",
        TypeClass::Convertible => "integer or float, scalar or vector",
        TypeClass::RayPrecision => "f32 or f64",
        TypeClass::Struct => "a struct",
        TypeClass::UIndex => "u32, u32x2 or u32x3 (the buffer's dimensionality)",
        TypeClass::Storable => "the element type (anything but node)",
        TypeClass::AtomicAdd | TypeClass::AtomicExch => "i32, u32, i64, u64, f32",
        TypeClass::AtomicInt => "i32, u32, i64, u64",
        TypeClass::F32Only => "f32",
    }
}

fn operand(k: OperandKind) -> String {
    match k {
        OperandKind::Value(r) => format!(
            "value:{}",
            match r {
                TyRule::Ctrl => "T",
                TyRule::Elem => "elem(T)",
                TyRule::Src => "S",
                TyRule::Pred => "pred",
                TyRule::U32 => "u32",
                TyRule::Node => "node",
                TyRule::Vec3OfCtrl => "Tx3",
                TyRule::F32x3 => "f32x3",
                TyRule::BufIndex => "index",
                TyRule::TexCoord => "coord",
                TyRule::FieldTy => "field type",
                TyRule::AttrTy => "attribute type",
                TyRule::AnyReg => "register",
                TyRule::Param => "parameter type",
            }
        ),
        OperandKind::InOutReg => "payload register (read and written)".into(),
        OperandKind::Block => "block".into(),
        OperandKind::Var => "variable".into(),
        OperandKind::Buffer => "buffer".into(),
        OperandKind::Texture => "texture".into(),
        OperandKind::Attr => "attribute".into(),
        OperandKind::PayloadField => "payload field".into(),
        OperandKind::StructField => "field".into(),
        OperandKind::RayType => "ray type".into(),
        OperandKind::Semantic => "semantic".into(),
        OperandKind::Xform => "transform kind".into(),
        OperandKind::Swizzle => "swizzle".into(),
        OperandKind::Lane => "lane".into(),
        OperandKind::Slot => "slot".into(),
        OperandKind::Scopes => "scopes".into(),
        OperandKind::Str => "string".into(),
        OperandKind::Callee => "@callable".into(),
    }
}

fn generate() -> String {
    let mut out = String::from(
        "# Instruction reference\n\n\
         Generated from the opcode table in `crates/rtx-ir/src/opcodes.rs` by the `spec` test of\n\
         `rtx-ir`; do not edit by hand (run `RTXC_TEST_BLESS=1 cargo test -p rtx-ir --test spec`).\n\
         `T` is the controlling type (the first `.suffix`), `S` the source type of conversions.\n\
         Lane-wise operations apply to each lane of a vector independently. The exact numeric\n\
         rules every executor follows are in `semantics.md`.\n\n",
    );
    for op in Opcode::ALL {
        let i = op.info();
        out.push_str(&format!("### `{}`\n\n{}\n\n", i.keyword, i.summary));
        let mut sig: Vec<String> = i.operands.iter().map(|k| operand(*k)).collect();
        if let Some(v) = i.variadic {
            sig.push(format!("{}...", operand(v)));
        }
        out.push_str(&format!(
            "- operands: {}\n",
            if sig.is_empty() {
                "none".into()
            } else {
                sig.join(", ")
            }
        ));
        out.push_str(&format!(
            "- type suffix: {}{}\n",
            class(i.types),
            i.src_types
                .map_or(String::new(), |c| format!("; source suffix: {}", class(c)))
        ));
        let result = match i.result {
            ResultRule::None => "none",
            ResultRule::Ctrl => "T",
            ResultRule::OptCtrl => "T when a suffix is given",
            ResultRule::Elem => "elem(T)",
            ResultRule::Pred => "pred",
            ResultRule::FieldTy => "the field's type",
            ResultRule::Swizzled => "elem(T) with as many lanes as the pattern",
        };
        out.push_str(&format!("- result: {result}\n"));
        let kinds: Vec<&str> = i.kinds.iter().map(ProgramKind::keyword).collect();
        out.push_str(&format!(
            "- programs: {}\n",
            if kinds.len() == ProgramKind::ALL.len() {
                "all".to_string()
            } else {
                kinds.join(", ")
            }
        ));
        let mut flags = Vec::new();
        if i.is_terminator() {
            flags.push("terminator");
        }
        if i.has_side_effect() {
            flags.push("side effect (never removed or reordered)");
        }
        if i.suspends() {
            flags.push("may suspend (live registers are saved around it)");
        }
        if !flags.is_empty() {
            out.push_str(&format!("- flags: {}\n", flags.join(", ")));
        }
        let ex = EXAMPLES
            .iter()
            .find(|(k, _)| *k == i.keyword)
            .map(|(_, e)| *e)
            .unwrap_or_else(|| panic!("no example for `{}`", i.keyword));
        out.push_str(&format!("\n```\n{ex}\n```\n\n"));
    }
    out
}

#[test]
fn instruction_reference_matches_the_table() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../ir-spec/instructions.md");
    let want = generate();
    let have = std::fs::read_to_string(&path).unwrap_or_default();
    if have != want {
        if std::env::var_os("RTXC_TEST_BLESS").is_some() {
            std::fs::write(&path, want).unwrap();
            return;
        }
        panic!("{} is out of date with the opcode table; run RTXC_TEST_BLESS=1 cargo test -p rtx-ir --test spec", path.display());
    }
}

#[test]
fn every_example_names_its_opcode() {
    assert_eq!(EXAMPLES.len(), Opcode::ALL.len());
    for (k, e) in EXAMPLES {
        assert!(Opcode::from_keyword(k).is_some(), "`{k}` is not an opcode");
        let word = e
            .split_whitespace()
            .find(|w| {
                w.split('.')
                    .next()
                    .is_some_and(|p| Opcode::from_keyword(p).is_some() || k.starts_with(p))
            })
            .unwrap_or("");
        assert!(word.starts_with(k), "the example for `{k}` uses `{word}`");
    }
}
