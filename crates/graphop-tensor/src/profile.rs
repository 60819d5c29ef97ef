//! Wall time per kind of tape work on this thread, for `cargo xtask perf train|plan
//! --profile`: off unless [`profile`] runs, and then one clock read per recorded node.
//!
//! Forward: the time since the previous node was recorded (or since the tape started, or a
//! [`section`] ended) goes to the kind of the node being recorded — its op's computation
//! plus whatever the caller did between the two nodes. Backward: each node's gradient
//! propagation, timed on its own. A no-grad MLP run as one
//! [`Mlp::forward_into`](crate::Mlp::forward_into) call is its own kind. Work outside tapes
//! counts only inside a [`section`]. Each entry also holds the part of its time spent inside
//! matrix products (timed by `product`), so that the rest — what the op does beyond its products —
//! is seen per kind.

use std::cell::{Cell, RefCell};
use std::collections::BTreeMap;
use std::time::Instant;

/// Accumulated wall time and calls of one kind of work.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Entry {
    /// Seconds.
    pub seconds: f64,
    /// Calls (nodes recorded, gradients propagated, sections run).
    pub calls: u64,
    /// Seconds of [`Entry::seconds`] spent inside matrix products.
    pub product_seconds: f64,
}

/// Time per `(phase, kind)`: phase `forward`, `backward` or `other` (sections).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct OpProfile {
    /// The entries, sorted by phase and kind.
    pub entries: BTreeMap<(&'static str, &'static str), Entry>,
}

impl OpProfile {
    /// Seconds summed over every entry (over threads, when shards were merged in).
    pub fn total(&self) -> f64 {
        self.entries.values().map(|e| e.seconds).sum()
    }

    /// Adds `other`'s entries to these.
    pub fn merge(&mut self, other: OpProfile) {
        for (k, e) in other.entries {
            let mine = self.entries.entry(k).or_default();
            mine.seconds += e.seconds;
            mine.calls += e.calls;
            mine.product_seconds += e.product_seconds;
        }
    }

    /// Seconds inside matrix products, summed over every entry.
    pub fn product_total(&self) -> f64 {
        self.entries.values().map(|e| e.product_seconds).sum()
    }

    fn add(&mut self, phase: &'static str, kind: &'static str, seconds: f64, products: f64) {
        let e = self.entries.entry((phase, kind)).or_default();
        e.seconds += seconds;
        e.calls += 1;
        e.product_seconds += products;
    }
}

struct State {
    profile: OpProfile,
    mark: Instant,
    /// Seconds inside [`product`] since the last entry was added.
    products: f64,
}

impl State {
    /// Adds an entry of `seconds`, charging it the product time accumulated since the last.
    fn add(&mut self, phase: &'static str, kind: &'static str, seconds: f64) {
        let products = std::mem::take(&mut self.products);
        self.profile.add(phase, kind, seconds, products);
    }
}

thread_local! {
    static ON: Cell<bool> = const { Cell::new(false) };
    static STATE: RefCell<Option<State>> = const { RefCell::new(None) };
}

/// Runs `f` with profiling on for this thread; returns its result and what it recorded
/// (also added to an enclosing profile, if any).
pub fn profile<T>(f: impl FnOnce() -> T) -> (T, OpProfile) {
    let fresh = State {
        profile: OpProfile::default(),
        mark: Instant::now(),
        products: 0.0,
    };
    let outer = STATE.with(|s| s.replace(Some(fresh)));
    let was_on = ON.with(|o| o.replace(true));
    let out = f();
    let inner = STATE.with(|s| s.replace(outer)).map(|s| s.profile);
    ON.with(|o| o.set(was_on));
    let inner = inner.unwrap_or_default();
    add(inner.clone());
    (out, inner)
}

/// [`profile`] when `on`, else `f` alone with an empty profile (for workers of a profiled
/// caller: pass them [`is_active`] of the caller's thread).
pub fn profile_if<T>(on: bool, f: impl FnOnce() -> T) -> (T, OpProfile) {
    if on {
        profile(f)
    } else {
        (f(), OpProfile::default())
    }
}

/// Whether a [`profile`] is running on this thread.
pub fn is_active() -> bool {
    ON.with(Cell::get)
}

/// Adds `p` (recorded on another thread) to this thread's running profile, if any.
pub fn add(p: OpProfile) {
    if !is_active() {
        return;
    }
    STATE.with(|s| {
        if let Some(st) = s.borrow_mut().as_mut() {
            st.profile.merge(p);
        }
    });
}

/// Runs `f` (work outside any tape) and, when profiling, counts its time as `kind` in phase
/// `other`; the next node's forward time starts after it.
pub fn section<T>(kind: &'static str, f: impl FnOnce() -> T) -> T {
    if !is_active() {
        return f();
    }
    let start = Instant::now();
    let out = f();
    let now = Instant::now();
    with_state(|st| {
        st.add("other", kind, (now - start).as_secs_f64());
        st.mark = now;
    });
    out
}

fn with_state(f: impl FnOnce(&mut State)) {
    STATE.with(|s| {
        if let Some(st) = s.borrow_mut().as_mut() {
            f(st);
        }
    });
}

/// Restarts the forward clock (a tape starts).
pub(crate) fn restart() {
    if is_active() {
        with_state(|st| {
            st.mark = Instant::now();
            st.products = 0.0;
        });
    }
}

/// Counts the time since the last mark as the forward time of a node of `kind`.
pub(crate) fn forward(kind: &'static str) {
    if is_active() {
        let now = Instant::now();
        with_state(|st| {
            let seconds = (now - st.mark).as_secs_f64();
            st.add("forward", kind, seconds);
            st.mark = now;
        });
    }
}

/// The clock when profiling (start of a backward node).
pub(crate) fn clock() -> Option<Instant> {
    is_active().then(Instant::now)
}

/// Counts the time since `start` (from [`clock`]) as backward work of `kind`.
pub(crate) fn backward(kind: &'static str, start: Option<Instant>) {
    if let Some(start) = start {
        let s = start.elapsed().as_secs_f64();
        with_state(|st| st.add("backward", kind, s));
    }
}

/// Runs the matrix product `f`; when profiling, its time is counted as product time of the
/// entry it falls in (the node being recorded or propagated, or the section).
pub(crate) fn product<T>(f: impl FnOnce() -> T) -> T {
    if !is_active() {
        return f();
    }
    let start = Instant::now();
    let out = f();
    let s = start.elapsed().as_secs_f64();
    with_state(|st| st.products += s);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profiles_nest_and_are_off_outside() {
        forward("outside");
        assert!(!is_active());
        let ((), outer) = profile(|| {
            forward("a");
            let ((), inner) = profile(|| section("s", || forward("b")));
            assert_eq!(inner.entries.len(), 2);
            let start = clock();
            product(|| std::thread::sleep(std::time::Duration::from_millis(2)));
            backward("c", start);
        });
        let keys: Vec<_> = outer.entries.keys().copied().collect();
        assert_eq!(
            keys,
            [
                ("backward", "c"),
                ("forward", "a"),
                ("forward", "b"),
                ("other", "s")
            ]
        );
        assert!(outer.entries.values().all(|e| e.calls == 1));
        let c = outer.entries[&("backward", "c")];
        assert!(
            c.product_seconds >= 0.002 && c.product_seconds <= c.seconds,
            "{c:?}"
        );
        assert_eq!(outer.entries[&("forward", "a")].product_seconds, 0.0);
        let ((), off) = profile_if(false, || forward("d"));
        assert!(off.entries.is_empty());
    }
}
