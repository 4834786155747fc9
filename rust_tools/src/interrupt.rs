//! Cooperative interruption of long loops (Ctrl-C from Python) without any Python dependency.
//!
//! A caller that runs long work installs a check with [`with_check`]: the bindings pass a plain
//! function asking the interpreter whether a signal is pending. The long loops of the cores
//! account their work on a [`Budget`], which polls the check about every [`POLL_WORK`] units and
//! turns a pending interruption into [`ToolError::Interrupted`]. Without an installed check (Rust
//! callers, unit tests) polling costs an add and a compare.

use std::cell::Cell;

use crate::error::{ToolError, ToolResult};

/// Units of inner-loop work (cell visits, heap pops, point tests) between two polls: a few
/// milliseconds, so an interruption is seen quickly and the check costs nothing measurable.
pub const POLL_WORK: u64 = 1 << 22;

thread_local! {
    static CHECK: Cell<Option<fn() -> bool>> = const { Cell::new(None) };
}

/// Runs `f` with `check` installed on this thread (restored afterwards, also on panic);
/// `check` returns true when the work should stop.
pub fn with_check<R>(check: fn() -> bool, f: impl FnOnce() -> R) -> R {
    struct Restore(Option<fn() -> bool>);
    impl Drop for Restore {
        fn drop(&mut self) {
            CHECK.with(|c| c.set(self.0));
        }
    }
    let _restore = Restore(CHECK.with(|c| c.replace(Some(check))));
    f()
}

/// Asks the installed check now: `Err(Interrupted)` when it says stop.
pub fn poll() -> ToolResult<()> {
    match CHECK.with(|c| c.get()) {
        Some(check) if check() => Err(ToolError::Interrupted),
        _ => Ok(()),
    }
}

/// Work done since the last poll.
#[derive(Debug, Default)]
pub struct Budget {
    spent: u64,
}

impl Budget {
    pub fn new() -> Self {
        Self::default()
    }

    /// Accounts `work` units; polls once [`POLL_WORK`] units have accumulated.
    #[inline]
    pub fn spend(&mut self, work: u64) -> ToolResult<()> {
        self.spent += work;
        if self.spent >= POLL_WORK {
            self.spent = 0;
            poll()
        } else {
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn always() -> bool {
        true
    }
    fn never() -> bool {
        false
    }

    #[test]
    fn a_check_stops_the_budget_and_is_restored() {
        let mut b = Budget::new();
        assert!(b.spend(POLL_WORK).is_ok(), "no check installed: never interrupted");
        let got = with_check(always, || {
            let mut b = Budget::new();
            (b.spend(POLL_WORK - 1), b.spend(1))
        });
        assert_eq!(got, (Ok(()), Err(ToolError::Interrupted)));
        assert_eq!(with_check(never, || Budget::new().spend(POLL_WORK)), Ok(()));
        assert!(poll().is_ok(), "the check is removed after with_check");
    }
}
