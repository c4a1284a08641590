//! How a launch runs, whatever the executor: its fuel, recursion limit, printf filter,
//! whether exceptions run the exception program, and its time limit.

/// Which launch indices' `printf` lines are printed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PrintFilter {
    Off,
    All,
    /// Only the launch index given.
    Index([u32; 3]),
}

/// The limits and switches of a launch.
#[derive(Clone, Debug)]
pub struct Config {
    /// Instructions one launch index may execute, all programs together.
    pub fuel: u64,
    /// Nested `trace` and `call` depth allowed before STACK_OVERFLOW.
    pub max_depth: u32,
    pub printf: PrintFilter,
    /// Whether exceptions run the exception program (when off, they end the launch index quietly).
    pub exceptions: bool,
    /// The longest a launch may run, from the executor's start, all launch indices
    /// together; past it the launch stops with [`crate::Trap::TimeLimit`]. `None`: no limit but fuel.
    pub time_limit: Option<std::time::Duration>,
}

impl Default for Config {
    fn default() -> Config {
        Config {
            fuel: 10_000_000,
            max_depth: 31,
            printf: PrintFilter::All,
            exceptions: true,
            time_limit: None,
        }
    }
}
