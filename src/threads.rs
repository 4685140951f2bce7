//! The global thread pool: rayon's, with each worker pinned to a CPU of its own (Linux).
//!
//! Why (measured on the 2-vCPU machines this runs on, with a standalone rayon probe: 60 calls
//! of ~8 ms of parallel work, each after 40 ms of the caller sleeping or spinning): unpinned,
//! 23 to 34 of the 60 calls ran more than 1.5x slower than the fastest, at one-thread speed —
//! after an idle spell the scheduler often wakes both workers on the same CPU and leaves
//! them there for milliseconds; pinned, 0 of 60. Short parallel calls (a 256² cube map in
//! ~2.6 ms, a 1024² frame in ~10 ms) are exactly the ones that suffer. Pinning is what
//! OpenMP's `OMP_PROC_BIND` does. To see it in this repo: `benchmarks/speed.py
//! --no-single-thread` with and without `SPHEREMAP_NO_PIN=1` (cube 256: 15.7x pinned, 11.35x
//! unpinned, groups down to 8.05x, in one session of 2026-12-17).
//!
//! [`init_global_pool`] builds rayon's global pool (its thread count as rayon chooses it:
//! `RAYON_NUM_THREADS` or one per logical CPU) and pins worker `i` to the `i`-th CPU of the
//! process's affinity mask, only when there are at least as many allowed CPUs as workers.
//! `SPHEREMAP_NO_PIN` (set, any value) leaves the workers unpinned. The Python module calls
//! it when it is imported; Rust users may call it first thing. Elsewhere it does nothing.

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

/// Pins the calling thread to `cpu`; false if the system refused (or not Linux).
fn pin_to(cpu: usize) -> bool {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: as in `allowed_cpus`; CPU_SET writes inside the set (cpu < CPU_SETSIZE).
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &raw const set) == 0
        }
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = cpu;
        false
    }
}

/// Builds rayon's global pool with pinned workers (see the module docs). Returns whether
/// this call built it pinned: false if it was built already (by an earlier call or by
/// rayon's first use), if `SPHEREMAP_NO_PIN` is set, or if there are fewer allowed CPUs
/// than workers (then the pool is built unpinned).
pub fn init_global_pool() -> bool {
    let cpus = allowed_cpus();
    let wanted = std::env::var_os("SPHEREMAP_NO_PIN").is_none();
    let builder = rayon::ThreadPoolBuilder::new();
    let built = if wanted {
        // The worker count is rayon's own: inside the handler `current_num_threads` is the
        // pool being started. With fewer allowed CPUs than workers none is pinned.
        let mine = cpus.clone();
        builder
            .start_handler(move |i| {
                if rayon::current_num_threads() <= mine.len() {
                    pin_to(mine[i]);
                }
            })
            .build_global()
    } else {
        builder.build_global()
    };
    wanted && built.is_ok() && rayon::current_num_threads() <= cpus.len()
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
    fn pinning_a_thread_confines_it_and_the_pool_is_built_once() {
        let cpus = allowed_cpus();
        if let Some(&last) = cpus.last() {
            // A thread of its own, so the test runner's threads keep their mask.
            let seen = std::thread::spawn(move || (pin_to(last), allowed_cpus()))
                .join()
                .unwrap();
            assert_eq!(seen, (true, vec![last]));
        }
        // Whatever the first call did, a second cannot build the global pool again.
        init_global_pool();
        assert!(!init_global_pool());
    }
}
