//! The ground floor every stage shares: runtime values and the IR's exact arithmetic
//! (`value`), the evaluation of pure instructions (`eval`, which the passes fold with),
//! rays and transforms (`geom`), how a program stops (`Flow`, `Trap`) and the limits every
//! executor applies (`limits`), and what specialisation may assume about a scene (`facts`). No executor, host or scene lives here, so the host, the
//! interpreter, the JIT and the passes can all depend on it.

pub mod config;
pub mod eval;
pub mod facts;
pub mod geom;
pub mod limits;
pub mod protocol;
pub mod traversal;
pub mod value;

pub use eval::{eval_pure, is_pure, value_has_type};
pub use facts::{SceneFacts, VarBinding};
pub use geom::{transform_ray, Aabb, Ray, Transform};
pub use limits::{
    exception_name, time_limit_from_secs, time_limit_message, MAX_DEPTH, STACK_BYTES,
    TIME_CHECK_INTERVAL, TIME_CHECK_MASK,
};
pub use protocol::{AnyHit, Candidacy};
pub use value::{Scalar, Value};

/// The objects active for a program, which decide how its variables resolve (the paper's
/// dynamic inheritance). The ids mean whatever the host says they mean.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct Scope {
    pub geometry_instance: Option<u32>,
    pub geometry: Option<u32>,
    pub material: Option<u32>,
    pub node: Option<u32>,
}

impl Scope {
    /// A closest or any hit program's: the geometry instance hit and the material that
    /// shades it (the geometry is recorded too, though hit programs do not search it).
    pub fn hit(instance: u32, geometry: u32, material: u32) -> Scope {
        Scope {
            geometry_instance: Some(instance),
            geometry: Some(geometry),
            material: Some(material),
            node: None,
        }
    }

    /// An intersection or bounds program's: the geometry instance and its geometry.
    pub fn intersection(instance: u32, geometry: u32) -> Scope {
        Scope {
            geometry_instance: Some(instance),
            geometry: Some(geometry),
            material: None,
            node: None,
        }
    }

    /// A visit program's: the selector node.
    pub fn visit(node: u32) -> Scope {
        Scope {
            node: Some(node),
            ..Scope::default()
        }
    }
}

/// Whether traversal goes on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Flow {
    Continue,
    /// `terminate_ray` was called: stop traversal and shade the hit found.
    Terminate,
}

/// Why a program stopped other than by returning.
#[derive(Clone, Debug, PartialEq)]
pub enum Trap {
    /// An exception: the entry's exception program runs with the code.
    Exception { code: u32, detail: [u32; 3] },
    /// The launch ran out of fuel (a runaway loop).
    OutOfFuel,
    /// The launch ran past `Config::time_limit`; `program` was running when it was noticed.
    TimeLimit {
        limit: std::time::Duration,
        program: String,
    },
    /// The host could not serve a request (a missing variable, say): a launch error.
    Host(String),
}

impl std::fmt::Display for Trap {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            Trap::Exception { code, detail } => {
                write!(f, "exception {} (detail {detail:?})", exception_name(*code))
            }
            Trap::OutOfFuel => write!(
                f,
                "out of fuel: the program ran more instructions than allowed (a runaway loop?)"
            ),
            Trap::TimeLimit { limit, program } => {
                write!(f, "{}", time_limit_message(*limit, program))
            }
            Trap::Host(m) => write!(f, "{m}"),
        }
    }
}
