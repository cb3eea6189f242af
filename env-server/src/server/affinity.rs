//! CPU affinity of server threads (Linux).
//!
//! A cpg-mode step is a millisecond of compute between two messages. On a small VM the
//! round trip is dominated by waking threads on the other vCPU (an idle vCPU halts,
//! and the host takes hundreds of µs to run it again), and a client that spins to
//! avoid that slows the server's physics by 6–9 % when the two vCPUs share a core
//! (docs/benchmarks.md). Putting the client's thread, the server's I/O thread and both
//! libzmq I/O threads on one CPU turns every hand-off into a local context switch;
//! the workers, which run `step_many` and gait-mode episodes in parallel, keep every
//! CPU.

/// A set of CPUs, as `sched_getaffinity` reports it.
#[cfg(target_os = "linux")]
#[derive(Clone)]
pub struct CpuSet(libc::cpu_set_t);

/// A set of CPUs (thread affinity is only supported on Linux).
#[cfg(not(target_os = "linux"))]
#[derive(Clone, Debug)]
pub struct CpuSet;

#[cfg(not(target_os = "linux"))]
impl CpuSet {
    fn unsupported<T>() -> std::io::Result<T> {
        Err(std::io::Error::new(std::io::ErrorKind::Unsupported, "thread affinity is only supported on Linux"))
    }
    /// Unsupported here.
    pub fn of_current_thread() -> std::io::Result<Self> {
        Self::unsupported()
    }
    /// Unsupported here.
    pub fn single(_cpu: usize) -> std::io::Result<Self> {
        Self::unsupported()
    }
    /// Empty here.
    pub fn cpus(&self) -> Vec<usize> {
        Vec::new()
    }
    /// Unsupported here.
    pub fn apply_to_current_thread(&self) -> std::io::Result<()> {
        Self::unsupported()
    }
}

/// Pins the calling thread (and the threads it creates afterwards) to `cpu`, which
/// must be one it may use; returns the set it had.
pub fn pin_current_thread(cpu: usize) -> std::io::Result<CpuSet> {
    let all = CpuSet::of_current_thread()?;
    if !all.cpus().contains(&cpu) {
        return Err(std::io::Error::new(std::io::ErrorKind::InvalidInput, format!("this process may only use CPUs {:?}", all.cpus())));
    }
    CpuSet::single(cpu)?.apply_to_current_thread()?;
    Ok(all)
}

#[cfg(target_os = "linux")]
impl std::fmt::Debug for CpuSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.cpus()).finish()
    }
}

#[cfg(target_os = "linux")]
impl CpuSet {
    /// The CPUs the calling thread may run on.
    pub fn of_current_thread() -> std::io::Result<Self> {
        // SAFETY: cpu_set_t is plain data; the kernel fills at most its size.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(Self(set))
        }
    }

    /// The set holding only `cpu`.
    pub fn single(cpu: usize) -> std::io::Result<Self> {
        if cpu >= libc::CPU_SETSIZE as usize {
            return Err(std::io::Error::new(std::io::ErrorKind::InvalidInput, format!("CPU {cpu} is out of range")));
        }
        // SAFETY: as above; CPU_SET is given an index below CPU_SETSIZE.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            Ok(Self(set))
        }
    }

    /// The CPUs in the set.
    pub fn cpus(&self) -> Vec<usize> {
        // SAFETY: CPU_ISSET only reads the set, at indices below CPU_SETSIZE.
        (0..libc::CPU_SETSIZE as usize).filter(|&c| unsafe { libc::CPU_ISSET(c, &self.0) }).collect()
    }

    /// Restricts the calling thread (and threads it creates afterwards) to this set.
    pub fn apply_to_current_thread(&self) -> std::io::Result<()> {
        // SAFETY: passes a valid cpu_set_t of its own size; pid 0 is the calling thread.
        if unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &self.0) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
        Ok(())
    }
}
