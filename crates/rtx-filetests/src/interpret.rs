//! `; test interpret`: a launch on the reference interpreter against a [`TestHost`].
//!
//! Directives (comment lines):
//! - `; launch: @raygen W[xH[xD]]` runs every launch index (required).
//! - `; exception: @program` sets the entry's exception program.
//! - `; var: NAME = VALUE` sets a context variable; VALUE is an IR constant or `node N`.
//! - `; instance_var: I NAME = VALUE` sets a variable on geometry instance I.
//! - `; buffer: NAME = W[xH[xD]] [: V, V, ...]` binds a zeroed (or preset) buffer.
//! - `; instance: @intersection PRIMS [ch.RT=@prog] [ah.RT=@prog]` adds a geometry instance
//!   with one material; `ch.0` is the closest hit program for ray type 0, `ah.1` the any hit
//!   program for ray type 1. More `mat` words start further material slots.
//! - `; transform: I a b c d e f g h i j k l` gives instance I a 3x4 object-to-world matrix.
//! - `; bounds: @prog I N` runs a bounds program over primitives 0..N of instance I.
//! - `; miss: RT = @prog` sets the miss program of a ray type.
//! - `; config: fuel=N max_depth=N printf=off|all|X,Y,Z exceptions=on|off time_limit=SECONDS`.
//!
//! The output lists exceptions per launch index, printed lines, and every buffer.

use rtx_core::*;
use rtx_interp::testing::{TestBuffer, TestHost, TestInstance};
use rtx_interp::*;
use rtx_ir::*;
use std::collections::HashMap;

fn prog(m: &Module, word: &str) -> Result<ProgId, String> {
    let name = word
        .strip_prefix('@')
        .ok_or_else(|| format!("expected `@program`, found `{word}`"))?;
    m.find_program(name)
        .ok_or_else(|| format!("no program `@{name}`"))
}

fn size(word: &str) -> Result<[u32; 3], String> {
    let mut out = [1u32; 3];
    let parts: Vec<&str> = word.split('x').collect();
    if parts.is_empty() || parts.len() > 3 {
        return Err(format!("bad size `{word}`"));
    }
    for (i, p) in parts.iter().enumerate() {
        out[i] = p.trim().parse().map_err(|_| format!("bad size `{word}`"))?;
    }
    // Test launches and buffers stay small: at least 1 and at most 2^24 elements.
    let n: u64 = out.iter().map(|x| *x as u64).product();
    if n == 0 || n > 1 << 24 {
        return Err(format!("size `{word}` must have 1 to 2^24 elements"));
    }
    Ok(out)
}

fn value(m: &Module, ty: Type, text: &str) -> Result<Value, String> {
    let text = text.trim();
    if let Some(n) = text.strip_prefix("node") {
        return n
            .trim()
            .parse()
            .map(Value::Node)
            .map_err(|_| format!("bad node `{text}`"));
    }
    rtx_reader::parse_const(text, ty)
        .map(|c| Value::from_const(&c))
        .map_err(|e| format!("`{text}` as {}: {e}", m.type_name(ty)))
}

/// Splits `a, <b, c>, d` at top-level commas.
fn split_values(s: &str) -> Vec<&str> {
    let mut out = Vec::new();
    let (mut depth, mut start) = (0, 0);
    for (i, c) in s.char_indices() {
        match c {
            '<' => depth += 1,
            '>' => depth -= 1,
            ',' if depth == 0 => {
                out.push(s[start..i].trim());
                start = i + 1;
            }
            _ => {}
        }
    }
    if !s[start..].trim().is_empty() {
        out.push(s[start..].trim());
    }
    out
}

/// What a launch of a file's directives printed, and how many launch indices ended in an
/// error (a trap such as running out of fuel, not an IR exception, which the output lists).
pub struct Run {
    pub output: String,
    pub failed_indices: u64,
}

/// Runs the launch the directives of `src` describe; see [`run_launch`].
pub fn run(v: &Verified, src: &str) -> Result<String, String> {
    run_launch(v, src, None).map(|r| r.output)
}

/// Runs the launch on a thread whose stack holds `rtx_core::MAX_DEPTH` nested traces and
/// calls (the interpreter recurses natively; the main thread's stack holds far fewer).
/// `time_limit`, when given, replaces the file's `; config: time_limit=`.
pub fn run_launch(
    v: &Verified,
    src: &str,
    time_limit: Option<std::time::Duration>,
) -> Result<Run, String> {
    std::thread::scope(|s| {
        std::thread::Builder::new()
            .name("rtx-interpret".into())
            .stack_size(rtx_core::STACK_BYTES)
            .spawn_scoped(s, || run_here(v, src, time_limit))
            .map_err(|e| format!("cannot start the launch thread: {e}"))?
            .join()
            .map_err(|_| "the launch thread panicked".to_string())?
    })
}

/// A file's launch as its directives describe it: the brute-force scene and buffers, the
/// configuration, the entry point and what to run and print after it.
pub struct Directives {
    pub host: TestHost,
    pub config: Config,
    pub raygen: ProgId,
    pub dim: [u32; 3],
    pub exception: Option<ProgId>,
    /// The written buffers, in the order the output lists them.
    pub buffer_order: Vec<String>,
    /// `; bounds:` runs: the program, the instance and the primitive count.
    pub bounds: Vec<(ProgId, u32, u32)>,
}

fn run_here(
    v: &Verified,
    src: &str,
    time_limit: Option<std::time::Duration>,
) -> Result<Run, String> {
    let d = directives(v, src, time_limit)?;
    run_directives(v, d)
}

/// Parses the launch directives of `src` (`time_limit`, when given, replaces the file's).
pub fn directives(
    v: &Verified,
    src: &str,
    time_limit: Option<std::time::Duration>,
) -> Result<Directives, String> {
    let m = v.module();
    let mut host = TestHost::new(m);
    let mut config = Config::default();
    let mut launch: Option<(ProgId, [u32; 3])> = None;
    let mut exception = None;
    let mut buffer_order = Vec::new();
    let mut bounds = Vec::new();
    for line in src.lines() {
        let Some(rest) = line.trim_start().strip_prefix(';') else {
            continue;
        };
        let rest = rest.trim();
        let Some((key, arg)) = rest.split_once(':') else {
            continue;
        };
        let arg = arg.trim();
        match key.trim() {
            "launch" => {
                let mut w = arg.split_whitespace();
                let p = prog(m, w.next().unwrap_or(""))?;
                launch = Some((p, size(w.next().unwrap_or("1"))?));
            }
            "exception" => exception = Some(prog(m, arg)?),
            "var" => {
                let (name, val) = arg.split_once('=').ok_or("expected `NAME = VALUE`")?;
                let name = name.trim();
                let decl = m
                    .variables
                    .iter()
                    .find(|d| d.name == name)
                    .ok_or_else(|| format!("no variable `{name}`"))?;
                host.variables
                    .insert(name.to_string(), value(m, decl.ty, val)?);
            }
            "instance_var" => {
                let (lhs, val) = arg.split_once('=').ok_or("expected `I NAME = VALUE`")?;
                let mut w = lhs.split_whitespace();
                let i: usize = w
                    .next()
                    .and_then(|x| x.parse().ok())
                    .ok_or("expected an instance index")?;
                let name = w.next().ok_or("expected a variable name")?;
                let decl = m
                    .variables
                    .iter()
                    .find(|d| d.name == name)
                    .ok_or_else(|| format!("no variable `{name}`"))?;
                let v = value(m, decl.ty, val)?;
                host.instances
                    .get_mut(i)
                    .ok_or("no such instance yet")?
                    .variables
                    .insert(name.to_string(), v);
            }
            "buffer" => {
                let (name, rhs) = arg
                    .split_once('=')
                    .ok_or("expected `NAME = SIZE [: VALUES]`")?;
                let name = name.trim();
                let (elem, texture) = match m.buffers.iter().find(|d| d.name == name) {
                    // Read-only inputs are not printed.
                    Some(d) => (d.elem, !d.access.can_write()),
                    None => (
                        m.textures
                            .iter()
                            .find(|d| d.name == name)
                            .ok_or_else(|| format!("no buffer or texture `{name}`"))?
                            .elem,
                        true,
                    ),
                };
                let (sz, vals) = match rhs.split_once(':') {
                    Some((a, b)) => (a, Some(b)),
                    None => (rhs, None),
                };
                let mut buf = TestBuffer::zeroed(size(sz.trim())?, elem, m);
                if let Some(vals) = vals {
                    let vs = split_values(vals);
                    if vs.len() != buf.data.len() {
                        return Err(format!(
                            "buffer `{name}` has {} elements but {} values are given",
                            buf.data.len(),
                            vs.len()
                        ));
                    }
                    for (slot, t) in buf.data.iter_mut().zip(vs) {
                        *slot = value(m, elem, t)?;
                    }
                }
                host.add_buffer(name, buf);
                if !texture {
                    buffer_order.push(name.to_string());
                }
            }
            "instance" => {
                let mut w = arg.split_whitespace();
                let intersection = prog(m, w.next().unwrap_or(""))?;
                let primitives = w
                    .next()
                    .and_then(|x| x.parse().ok())
                    .ok_or("expected a primitive count")?;
                let mut materials = vec![HashMap::new()];
                for word in w {
                    if word == "mat" {
                        materials.push(HashMap::new());
                        continue;
                    }
                    let (k, p) = word
                        .split_once('=')
                        .ok_or_else(|| format!("bad word `{word}`"))?;
                    let (which, rt) = k
                        .split_once('.')
                        .ok_or_else(|| format!("bad word `{word}`"))?;
                    let rt: u32 = rt
                        .parse()
                        .map_err(|_| format!("bad ray type in `{word}`"))?;
                    let p = prog(m, p)?;
                    let slot: &mut (Option<ProgId>, Option<ProgId>) =
                        materials.last_mut().unwrap().entry(rt).or_default();
                    match which {
                        "ch" => slot.0 = Some(p),
                        "ah" => slot.1 = Some(p),
                        _ => return Err(format!("bad word `{word}` (ch.RT or ah.RT)")),
                    }
                }
                host.instances.push(TestInstance {
                    intersection,
                    primitives,
                    materials,
                    transform: None,
                    variables: HashMap::new(),
                });
            }
            "transform" => {
                let nums: Vec<f64> = arg
                    .split_whitespace()
                    .map(|x| x.parse::<f64>())
                    .collect::<Result<_, _>>()
                    .map_err(|_| "bad number in transform")?;
                if nums.len() != 13 {
                    return Err("transform: instance index and 12 numbers".into());
                }
                let i = nums[0] as usize;
                let mut o2w = [[0.0; 4]; 3];
                for r in 0..3 {
                    for c in 0..4 {
                        o2w[r][c] = nums[1 + r * 4 + c];
                    }
                }
                let w2o = invert(&o2w).ok_or("transform is singular")?;
                host.instances
                    .get_mut(i)
                    .ok_or("no such instance yet")?
                    .transform = Some(Transform {
                    object_to_world: o2w,
                    world_to_object: w2o,
                });
            }
            "bounds" => {
                let mut w = arg.split_whitespace();
                let p = prog(m, w.next().unwrap_or(""))?;
                let inst: u32 = w
                    .next()
                    .and_then(|x| x.parse().ok())
                    .ok_or("expected `@bounds INSTANCE PRIMS`")?;
                let n: u32 = w
                    .next()
                    .and_then(|x| x.parse().ok())
                    .ok_or("expected `@bounds INSTANCE PRIMS`")?;
                bounds.push((p, inst, n));
            }
            "miss" => {
                let (rt, p) = arg.split_once('=').ok_or("expected `RT = @prog`")?;
                host.miss.insert(
                    rt.trim().parse().map_err(|_| "bad ray type")?,
                    prog(m, p.trim())?,
                );
            }
            "config" => {
                for kv in arg.split_whitespace() {
                    let (k, val) = kv.split_once('=').ok_or("expected key=value")?;
                    match k {
                        "fuel" => config.fuel = val.parse().map_err(|_| "bad fuel")?,
                        "max_depth" => {
                            config.max_depth = val.parse().map_err(|_| "bad max_depth")?
                        }
                        "exceptions" => config.exceptions = val == "on",
                        "time_limit" => {
                            config.time_limit = Some(
                                val.parse::<f64>()
                                    .ok()
                                    .and_then(rtx_core::time_limit_from_secs)
                                    .ok_or("bad time_limit (seconds)")?,
                            )
                        }
                        "printf" => {
                            config.printf = match val {
                                "off" => PrintFilter::Off,
                                "all" => PrintFilter::All,
                                idx => {
                                    let s = size(&idx.replace(',', "x"))?;
                                    PrintFilter::Index([
                                        s[0],
                                        if idx.matches(',').count() >= 1 {
                                            s[1]
                                        } else {
                                            0
                                        },
                                        if idx.matches(',').count() >= 2 {
                                            s[2]
                                        } else {
                                            0
                                        },
                                    ])
                                }
                            }
                        }
                        _ => return Err(format!("unknown config key `{k}`")),
                    }
                }
            }
            _ => {}
        }
    }
    host.finish();
    let (raygen, dim) = launch.ok_or("an interpret test needs `; launch: @raygen SIZE`")?;
    if time_limit.is_some() {
        config.time_limit = time_limit;
    }
    if config.max_depth > MAX_DEPTH {
        return Err(format!(
            "config: max_depth={} is above the maximum of {MAX_DEPTH}",
            config.max_depth
        ));
    }
    for (p, kind) in [
        (Some(raygen), ProgramKind::RayGen),
        (exception, ProgramKind::Exception),
    ] {
        if let Some(p) = p.filter(|p| m.program(*p).kind != kind) {
            return Err(format!(
                "`@{}` is {}; `; {}:` takes {}",
                m.program(p).name,
                m.program(p).kind.described(),
                if kind == ProgramKind::RayGen {
                    "launch"
                } else {
                    "exception"
                },
                kind.described()
            ));
        }
    }
    Ok(Directives {
        host,
        config,
        raygen,
        dim,
        exception,
        buffer_order,
        bounds,
    })
}

fn run_directives(v: &Verified, d: Directives) -> Result<Run, String> {
    let m = v.module();
    let Directives {
        host,
        config,
        raygen,
        dim,
        exception,
        buffer_order,
        bounds,
    } = d;
    let interp = Interpreter::new(v, config);
    let mut out = String::new();
    let mut failed_indices = 0;
    for z in 0..dim[2] {
        for y in 0..dim[1] {
            for x in 0..dim[0] {
                match interp.launch_index(&host, raygen, exception, [x, y, z], dim) {
                    Ok(LaunchOutcome::Completed) => {}
                    Ok(LaunchOutcome::Exception { code }) => out.push_str(&format!(
                        "exception at [{x}, {y}, {z}]: {}\n",
                        exception_name(code)
                    )),
                    Err(e) => {
                        failed_indices += 1;
                        out.push_str(&format!("error at [{x}, {y}, {z}]: {e}\n"));
                    }
                }
            }
        }
    }
    for (p, inst, n) in bounds {
        for prim in 0..n {
            let scope = Scope {
                geometry_instance: Some(inst),
                geometry: Some(inst),
                ..Default::default()
            };
            match interp.bounds(&host, p, &scope, prim) {
                Ok(Some((lo, hi))) => out.push_str(&format!(
                    "bounds @{} {prim}: {lo:?} {hi:?}\n",
                    m.program(p).name
                )),
                Ok(None) => out.push_str(&format!("bounds @{} {prim}: none\n", m.program(p).name)),
                Err(e) => {
                    failed_indices += 1;
                    out.push_str(&format!(
                        "bounds @{} {prim}: error: {e}\n",
                        m.program(p).name
                    ))
                }
            }
        }
    }
    for l in host.printed.borrow().iter() {
        out.push_str(&format!("printf: {l}\n"));
    }
    for name in &buffer_order {
        let b = host.buffers[name].borrow();
        out.push_str(&dump_buffer(name, &b));
    }
    Ok(Run {
        output: out,
        failed_indices,
    })
}

/// One line per row: `name = [..]` for 1D, `name[y] = [..]` for 2D, `name[z][y]` for 3D.
pub fn dump_buffer(name: &str, b: &TestBuffer) -> String {
    let mut out = String::new();
    let w = b.size[0] as usize;
    for z in 0..b.size[2] as usize {
        for y in 0..b.size[1] as usize {
            let start = (z * b.size[1] as usize + y) * w;
            let row: Vec<String> = b.data[start..start + w]
                .iter()
                .map(value::display)
                .collect();
            let label = match (b.size[1], b.size[2]) {
                (1, 1) => name.to_string(),
                (_, 1) => format!("{name}[{y}]"),
                _ => format!("{name}[{z}][{y}]"),
            };
            out.push_str(&format!("{label} = [{}]\n", row.join(", ")));
        }
    }
    out
}

/// The inverse of an affine 3x4 matrix, or None if singular.
pub fn invert(m: &[[f64; 4]; 3]) -> Option<[[f64; 4]; 3]> {
    let a = |r: usize, c: usize| m[r][c];
    let det = a(0, 0) * (a(1, 1) * a(2, 2) - a(1, 2) * a(2, 1))
        - a(0, 1) * (a(1, 0) * a(2, 2) - a(1, 2) * a(2, 0))
        + a(0, 2) * (a(1, 0) * a(2, 1) - a(1, 1) * a(2, 0));
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let inv_det = 1.0 / det;
    let mut r = [[0.0; 4]; 3];
    r[0][0] = (a(1, 1) * a(2, 2) - a(1, 2) * a(2, 1)) * inv_det;
    r[0][1] = (a(0, 2) * a(2, 1) - a(0, 1) * a(2, 2)) * inv_det;
    r[0][2] = (a(0, 1) * a(1, 2) - a(0, 2) * a(1, 1)) * inv_det;
    r[1][0] = (a(1, 2) * a(2, 0) - a(1, 0) * a(2, 2)) * inv_det;
    r[1][1] = (a(0, 0) * a(2, 2) - a(0, 2) * a(2, 0)) * inv_det;
    r[1][2] = (a(0, 2) * a(1, 0) - a(0, 0) * a(1, 2)) * inv_det;
    r[2][0] = (a(1, 0) * a(2, 1) - a(1, 1) * a(2, 0)) * inv_det;
    r[2][1] = (a(0, 1) * a(2, 0) - a(0, 0) * a(2, 1)) * inv_det;
    r[2][2] = (a(0, 0) * a(1, 1) - a(0, 1) * a(1, 0)) * inv_det;
    for row in r.iter_mut() {
        row[3] = -(row[0] * m[0][3] + row[1] * m[1][3] + row[2] * m[2][3]);
    }
    Some(r)
}
