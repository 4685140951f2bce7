//! The core's own worker pool: a [`rayon::ThreadPool`] of its own (never rayon's global one),
//! built lazily by the first parallel call and never at import, unpinned unless asked.
//!
//! # What it does
//! [`lease`] hands out the pool, building it on first use with [`num_threads`] workers:
//! [`set_num_threads`]`(Some(n))`, else rayon's own default (`RAYON_NUM_THREADS`, else the
//! CPUs available to the process). Every parallel loop reached from Python runs inside it
//! (`pool.install`, through the binding layer's `parallel` helper), so rayon's global pool is
//! never started by this library. Changing the worker count or the pinning ([`pin_workers`])
//! rebuilds the pool at the next call; a call already running keeps the pool it started on.
//!
//! # Pinning is opt-in
//! [`pin_workers`]`(true)` (or `SPHEREMAP_PIN_WORKERS=1` in the environment, read when the pool
//! is built) pins worker `i` to the `i`-th CPU of the process's affinity mask, only when there
//! are at least as many allowed CPUs as workers. It helps one process that owns the machine:
//! on the 2-vCPU machines this runs on, an unpinned pool often has both workers woken on one
//! CPU after an idle spell (23 to 34 of 60 short calls ran at one-thread speed, 0 of 60
//! pinned). It is off by default because a library cannot know it owns the machine: two
//! processes each with one worker (`RAYON_NUM_THREADS=1`) were both pinned to CPU 0 and took
//! 1.42 s each against 0.71 s alone; unpinned, each runs at its solo speed
//! (`tests/test_threads.py` holds that).
//!
//! # The fork rule
//! A forked child has only the thread that forked, so a pool inherited from its parent has no
//! workers and a call into it would wait forever. The pool records the pid of the process
//! that built it; a lease in a process with another pid (a forked child) forgets the
//! inherited pool ([`std::mem::forget`]: its threads do not exist here, so it must not be
//! dropped or joined), builds a fresh one and says so once ([`Lease::fresh_after_fork`]; the
//! binding turns it into a Python `RuntimeWarning`). The pool's slot is guarded by a spin
//! lock that `pthread_atfork` handlers take before a fork and release after it in both
//! processes, so a fork while another thread holds the lock cannot leave the child with a
//! lock nobody will release. The handlers are registered once, before the first pool is
//! built and outside the lock (glibc's fork holds its own handler lock while it runs them).

use std::cell::UnsafeCell;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Once};

use crate::error::{invalid, Result};

/// The most workers [`set_num_threads`] accepts: far above the CPU count of any machine this
/// targets (each worker costs a stack), low enough that a typo cannot ask for a million.
pub const MAX_THREADS: usize = 1024;

/// The environment variable that turns pinning on (value `1`) when no [`pin_workers`] call
/// has decided it.
pub const PIN_ENV: &str = "SPHEREMAP_PIN_WORKERS";

/// The CPUs this process may run on, in order (Linux; empty elsewhere or on error).
pub fn allowed_cpus() -> Vec<usize> {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: cpu_set_t is plain data (zeroed is the empty set); sched_getaffinity writes
        // at most size_of::<cpu_set_t>() bytes into it; CPU_ISSET reads it.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &raw mut set) != 0
            {
                return Vec::new();
            }
            (0..libc::CPU_SETSIZE as usize)
                .filter(|&c| libc::CPU_ISSET(c, &set))
                .collect()
        }
    }
    #[cfg(not(target_os = "linux"))]
    Vec::new()
}

/// Confines the calling thread to `cpus`; false if the system refused (or not Linux).
fn set_affinity(cpus: &[usize]) -> bool {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: as in `allowed_cpus`; CPU_SET writes inside the set (cpu < CPU_SETSIZE).
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            for &cpu in cpus.iter().filter(|&&c| c < libc::CPU_SETSIZE as usize) {
                libc::CPU_SET(cpu, &mut set);
            }
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &raw const set) == 0
        }
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = cpus;
        false
    }
}

/// Pins the calling thread to `cpu`; false if the system refused (or not Linux).
fn pin_to(cpu: usize) -> bool {
    set_affinity(&[cpu])
}

/// The CPUs `threads` pinned workers use: the first `threads` of `cpus`, or none when there
/// are fewer allowed CPUs than workers (then the pool is unpinned).
fn pin_plan(cpus: &[usize], threads: usize) -> Vec<usize> {
    if threads <= cpus.len() {
        cpus[..threads].to_vec()
    } else {
        Vec::new()
    }
}

/// Rayon's default worker count, read as rayon reads it (`RAYON_NUM_THREADS` when it is a
/// positive integer, else the CPUs available to the process), capped as rayon caps it.
fn default_threads() -> usize {
    let env = std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|s| s.parse::<usize>().ok())
        .filter(|&n| n > 0);
    let n = env
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, std::num::NonZero::get));
    n.min(rayon::max_num_threads())
}

fn pin_from_env() -> bool {
    std::env::var_os(PIN_ENV).is_some_and(|v| v == "1")
}

/// What a pool is built from; a lease rebuilds the pool when this differs from the built one.
#[derive(Clone, Debug, PartialEq, Eq)]
struct Config {
    threads: usize,
    pinned: Vec<usize>,
}

/// The slot's contents.
struct State {
    pool: Option<Arc<rayon::ThreadPool>>,
    /// What `pool` was built from.
    built: Option<Config>,
    /// The pid of the process that built `pool`.
    pid: u32,
    /// Set by [`set_num_threads`] / [`pin_workers`]; `None`: the default.
    threads: Option<usize>,
    pin: Option<bool>,
    /// Bumped by every setting change; `seen` is the value the last lease compared against.
    generation: u64,
    seen: u64,
    rebuilt_after_fork: bool,
}

/// A spin lock around [`State`]: no `std::sync::Mutex`, whose state after a fork is not
/// ours to repair; this one the atfork handlers hold across the fork.
struct Slot {
    locked: AtomicBool,
    state: UnsafeCell<State>,
}

// SAFETY: `state` is only reached through `SlotGuard`, which holds `locked`.
unsafe impl Sync for Slot {}

static SLOT: Slot = Slot {
    locked: AtomicBool::new(false),
    state: UnsafeCell::new(State {
        pool: None,
        built: None,
        pid: 0,
        threads: None,
        pin: None,
        generation: 0,
        seen: 0,
        rebuilt_after_fork: false,
    }),
};

fn acquire() {
    while SLOT
        .locked
        .compare_exchange_weak(false, true, Ordering::Acquire, Ordering::Relaxed)
        .is_err()
    {
        // Held for microseconds (settings) or one pool build (~0.1 ms): yield, then retry.
        std::thread::yield_now();
    }
}

fn release() {
    SLOT.locked.store(false, Ordering::Release);
}

struct SlotGuard;

impl SlotGuard {
    fn lock() -> Self {
        acquire();
        Self
    }

    // `&mut self` is the point: the state is borrowed for as long as this guard holds the lock.
    #[allow(clippy::unused_self)]
    fn state(&mut self) -> &mut State {
        // SAFETY: this guard holds the lock, and `&mut self` keeps the borrow unique.
        unsafe { &mut *SLOT.state.get() }
    }
}

impl Drop for SlotGuard {
    fn drop(&mut self) {
        release();
    }
}

#[cfg(target_os = "linux")]
extern "C" fn before_fork() {
    acquire();
}

#[cfg(target_os = "linux")]
extern "C" fn after_fork() {
    release();
}

/// Registers the fork handlers once (Linux; elsewhere `fork` is not how processes start).
fn register_fork_handlers() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        #[cfg(target_os = "linux")]
        // SAFETY: the handlers are plain `extern "C"` functions that only touch an atomic.
        unsafe {
            libc::pthread_atfork(Some(before_fork), Some(after_fork), Some(after_fork));
        }
    });
}

/// The pool for one parallel call.
pub struct Lease {
    pub pool: Arc<rayon::ThreadPool>,
    /// `Some(workers)` for the one lease that replaced a pool inherited through `fork` (once
    /// per process): the caller says so, with the fresh pool's worker count.
    pub fresh_after_fork: Option<usize>,
}

impl Lease {
    /// Runs `f` inside the pool: every rayon loop in it uses the pool's workers.
    pub fn install<T: Send>(&self, f: impl FnOnce() -> T + Send) -> T {
        self.pool.install(f)
    }
}

fn wanted(s: &State) -> Config {
    let threads = s.threads.unwrap_or_else(default_threads);
    let pinned = if s.pin.unwrap_or_else(pin_from_env) {
        pin_plan(&allowed_cpus(), threads)
    } else {
        Vec::new()
    };
    Config { threads, pinned }
}

fn build(c: &Config) -> Result<rayon::ThreadPool> {
    let cpus = c.pinned.clone();
    rayon::ThreadPoolBuilder::new()
        .num_threads(c.threads)
        .thread_name(|i| format!("spheremap-w{i}"))
        .start_handler(move |i| {
            if let Some(&cpu) = cpus.get(i) {
                pin_to(cpu);
            }
        })
        .build()
        .map_err(|e| invalid!("could not start {} worker thread(s): {e}", c.threads))
}

/// The pool, built now if this process has none yet or its settings changed since it was
/// built (see the module docs).
pub fn lease() -> Result<Lease> {
    register_fork_handlers();
    let pid = std::process::id();
    let mut g = SlotGuard::lock();
    let s = g.state();
    let mut forked = false;
    if s.pool.is_some() && s.pid != pid {
        // An inherited pool: its workers live in the parent only.
        std::mem::forget(s.pool.take());
        s.built = None;
        forked = true;
    }
    if s.pool.is_none() || s.seen != s.generation {
        s.seen = s.generation;
        let want = wanted(s);
        if s.built.as_ref() != Some(&want) {
            let pool = Arc::new(build(&want)?);
            // The old pool (if any) ends its workers once the calls running in it finish.
            s.pool = Some(pool);
            s.built = Some(want);
            s.pid = pid;
            s.rebuilt_after_fork |= forked;
        }
    }
    let pool = Arc::clone(s.pool.as_ref().expect("built above"));
    let fresh_after_fork = forked.then(|| pool.current_num_threads());
    Ok(Lease {
        pool,
        fresh_after_fork,
    })
}

/// Runs `f` inside the pool ([`lease`] and [`Lease::install`]), for Rust callers; the
/// binding layer uses [`lease`] itself to report a fork.
pub fn install<T: Send>(f: impl FnOnce() -> T + Send) -> Result<T> {
    Ok(lease()?.install(f))
}

/// Sets the worker count of the pool used from the next call on; `None`: rayon's default.
pub fn set_num_threads(n: Option<usize>) -> Result<()> {
    if let Some(n) = n {
        if !(1..=MAX_THREADS).contains(&n) {
            return Err(invalid!(
                "the number of threads must be in 1..={MAX_THREADS}, got {n}"
            ));
        }
    }
    let mut g = SlotGuard::lock();
    let s = g.state();
    s.threads = n;
    s.generation += 1;
    Ok(())
}

/// The worker count the next parallel call uses (does not start the pool).
pub fn num_threads() -> usize {
    let set = SlotGuard::lock().state().threads;
    set.unwrap_or_else(default_threads)
}

/// Turns pinning on or off for the pool used from the next call on. Returns the CPUs its
/// workers will be pinned to: empty when off, or when there are fewer allowed CPUs than
/// workers.
pub fn pin_workers(enable: bool) -> Vec<usize> {
    let threads = {
        let mut g = SlotGuard::lock();
        let s = g.state();
        s.pin = Some(enable);
        s.generation += 1;
        s.threads
    };
    if enable {
        pin_plan(&allowed_cpus(), threads.unwrap_or_else(default_threads))
    } else {
        Vec::new()
    }
}

/// What [`info`] reports.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PoolInfo {
    /// Whether this process has a pool running (an inherited one does not count).
    pub started: bool,
    /// The running pool's workers, else what the next call would use ([`num_threads`]).
    pub threads: usize,
    /// The CPUs the running pool's workers are pinned to (empty: unpinned or not started).
    pub pinned_cpus: Vec<usize>,
    /// The pid of the process that built the running pool.
    pub pid: Option<u32>,
    /// Whether this process replaced a pool inherited through `fork`.
    pub rebuilt_after_fork: bool,
}

/// The pool's state, without starting it.
pub fn info() -> PoolInfo {
    let pid = std::process::id();
    let (started, built, set, rebuilt) = {
        let mut g = SlotGuard::lock();
        let s = g.state();
        let started = s.pool.is_some() && s.pid == pid;
        (started, s.built.clone(), s.threads, s.rebuilt_after_fork)
    };
    match built.filter(|_| started) {
        Some(c) => PoolInfo {
            started: true,
            threads: c.threads,
            pinned_cpus: c.pinned,
            pid: Some(pid),
            rebuilt_after_fork: rebuilt,
        },
        None => PoolInfo {
            started: false,
            threads: set.unwrap_or_else(default_threads),
            pinned_cpus: Vec::new(),
            pid: None,
            rebuilt_after_fork: rebuilt,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_allowed_cpus_include_one_to_run_on() {
        let cpus = allowed_cpus();
        if cfg!(target_os = "linux") {
            assert!(!cpus.is_empty());
            assert!(cpus.windows(2).all(|w| w[0] < w[1]));
        }
    }

    #[test]
    fn pinning_a_thread_confines_it_and_unpinning_frees_it() {
        let cpus = allowed_cpus();
        if let Some(&last) = cpus.last() {
            // A thread of its own, so the test runner's threads keep their mask.
            let all = cpus.clone();
            let seen = std::thread::spawn(move || {
                let pinned = (pin_to(last), allowed_cpus());
                let freed = (set_affinity(&all), allowed_cpus());
                (pinned, freed)
            })
            .join()
            .unwrap();
            assert_eq!(seen, ((true, vec![last]), (true, cpus)));
        }
    }

    #[test]
    fn workers_are_pinned_only_when_each_can_have_a_cpu_of_its_own() {
        assert_eq!(pin_plan(&[3, 5, 7], 2), vec![3, 5]);
        assert_eq!(pin_plan(&[3, 5], 2), vec![3, 5]);
        assert_eq!(pin_plan(&[3], 2), Vec::<usize>::new());
    }

    /// The one test that touches the process-wide slot (tests run in parallel): settings,
    /// rebuilds, pinning and the info, in sequence.
    #[test]
    fn the_pool_is_built_lazily_and_rebuilt_when_its_settings_change() {
        assert!(set_num_threads(Some(0)).is_err());
        assert!(set_num_threads(Some(MAX_THREADS + 1)).is_err());
        set_num_threads(Some(2)).unwrap();
        assert_eq!(num_threads(), 2);
        let a = lease().unwrap();
        assert_eq!(a.pool.current_num_threads(), 2);
        assert!(a.fresh_after_fork.is_none());
        // The same settings: the same pool.
        set_num_threads(Some(2)).unwrap();
        assert!(Arc::ptr_eq(&a.pool, &lease().unwrap().pool));
        set_num_threads(Some(1)).unwrap();
        let b = lease().unwrap();
        assert!(!Arc::ptr_eq(&a.pool, &b.pool));
        assert_eq!(b.install(rayon::current_num_threads), 1);
        let i = info();
        assert!(i.started && i.threads == 1 && i.pid == Some(std::process::id()));
        assert!(!i.rebuilt_after_fork);

        // Pinned: each worker reports a mask of its own CPU.
        let cpus = allowed_cpus();
        let plan = pin_workers(true);
        assert_eq!(plan, pin_plan(&cpus, 1));
        let c = lease().unwrap();
        let masks = c.pool.broadcast(|_| allowed_cpus());
        if cfg!(target_os = "linux") {
            assert_eq!(masks, vec![vec![cpus[0]]]);
            assert_eq!(info().pinned_cpus, vec![cpus[0]]);
        }
        assert!(pin_workers(false).is_empty());
        let d = lease().unwrap();
        assert_eq!(d.pool.broadcast(|_| allowed_cpus()), vec![cpus.clone()]);
        assert!(info().pinned_cpus.is_empty());
        set_num_threads(None).unwrap();
        assert_eq!(num_threads(), default_threads());
    }
}
