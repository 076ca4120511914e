//! How much memory this process may still take, so that a long analysis
//! that would not fit is refused before it starts, with the setting that
//! makes it fit, instead of being killed by the kernel's out-of-memory
//! killer (or aborting on a failed allocation) an hour in.
//!
//! Two limits apply on Linux: the machine's `MemAvailable`
//! (`/proc/meminfo`: free memory plus the caches the kernel can drop), and
//! the limit of the control group the process runs in, which is how batch
//! systems (Slurm, Kubernetes, `systemd-run -p MemoryMax=`) hold a job to
//! what it asked for, whatever the node has. A third, an address-space
//! limit (`ulimit -v`, RLIMIT_AS), makes allocations fail instead. The
//! smallest one counts.

use std::path::{Path, PathBuf};

/// Memory this process may still take, and which limit that is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AvailableMemory {
    /// Bytes.
    pub bytes: u64,
    /// Where the figure comes from (`MemAvailable in /proc/meminfo`, or a
    /// control group's `memory.max` less its `memory.current`).
    pub source: String,
}

/// What this process may still allocate: the smaller of the machine's
/// `MemAvailable` and the headroom of every control group above it that
/// sets a limit (cgroup v2 `memory.max - memory.current`, or v1
/// `memory.limit_in_bytes - memory.usage_in_bytes`). `None` where neither
/// can be read (not Linux, or `/proc` not mounted). An address-space limit
/// (`ulimit -v`) counts too, less the process's virtual size.
pub fn available_memory() -> Option<AvailableMemory> {
    let mut best: Option<AvailableMemory> = None;
    let mut offer = |bytes: u64, source: String| {
        if best.as_ref().is_none_or(|b| bytes < b.bytes) {
            best = Some(AvailableMemory { bytes, source });
        }
    };
    if let Some(bytes) = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|text| mem_available(&text))
    {
        offer(bytes, "MemAvailable in /proc/meminfo".to_string());
    }
    if let Some(bytes) = address_space_headroom() {
        offer(
            bytes,
            "the address-space limit (ulimit -v): half of what this process's mappings and \
             its threads' malloc arenas leave of it"
                .to_string(),
        );
    }
    let cgroups = std::fs::read_to_string("/proc/self/cgroup").unwrap_or_default();
    for (directory, max_file, current_file) in cgroup_directories(&cgroups) {
        let read = |file: &str| std::fs::read_to_string(directory.join(file)).ok();
        let (Some(max), Some(current)) = (read(max_file), read(current_file)) else {
            continue;
        };
        let stat = read("memory.stat").unwrap_or_default();
        if let Some(headroom) = cgroup_headroom(&max, &current, &stat) {
            offer(
                headroom,
                format!(
                    "the control group limit {} less its {current_file} without the \
                     reclaimable file cache",
                    directory.join(max_file).display()
                ),
            );
        }
    }
    best
}

/// What an address-space limit (RLIMIT_AS), if one is set, leaves for the
/// memory estimates of this crate's callers, which count resident bytes:
/// see [`address_space_left`].
fn address_space_headroom() -> Option<u64> {
    #[cfg(target_os = "linux")]
    {
        let mut limit = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        // SAFETY: `limit` is a valid rlimit to fill.
        if unsafe { libc::getrlimit(libc::RLIMIT_AS, &mut limit) } != 0
            || limit.rlim_cur == libc::RLIM_INFINITY
        {
            return None;
        }
        let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get()) as u64;
        Some(address_space_left(
            limit.rlim_cur,
            &statm,
            page_size(),
            threads,
        ))
    }
    #[cfg(not(target_os = "linux"))]
    None
}

/// Address space that glibc reserves for the malloc arena of each thread
/// that allocates (HEAP_MAX_SIZE on 64-bit systems), mostly never touched.
const ARENA_RESERVATION: u64 = 64 << 20;

/// The resident bytes a process whose `/proc/self/statm` reads `statm`
/// (its first field, pages of `page` bytes, is the virtual size) can count
/// on under an address-space limit of `limit`, with `threads` worker
/// threads. The limit counts address space, not memory: every thread that
/// allocates reserves an arena ([`ARENA_RESERVATION`]), and buffers grown
/// by doubling map more than they fill. So the arenas of the threads and
/// of the main one come off first, and half of the rest is counted
/// (measured: a 200,000-cell `simulate` peaked at 2.3 times its resident
/// estimate in virtual size, and under limits between the two it aborted).
fn address_space_left(limit: u64, statm: &str, page: u64, threads: u64) -> u64 {
    let pages: u64 = statm
        .split_whitespace()
        .next()
        .and_then(|p| p.parse().ok())
        .unwrap_or(0);
    let arenas = (threads + 1).saturating_mul(ARENA_RESERVATION);
    limit
        .saturating_sub(pages.saturating_mul(page))
        .saturating_sub(arenas)
        / 2
}

#[cfg(target_os = "linux")]
fn page_size() -> u64 {
    // SAFETY: sysconf has no preconditions.
    let size = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    u64::try_from(size).unwrap_or(4096)
}

/// `bytes` in MiB below a GiB, else in GiB, for messages.
pub fn in_units(bytes: u64) -> String {
    let mib = bytes as f64 / (1u64 << 20) as f64;
    if mib < 1024.0 {
        format!("{mib:.1} MiB")
    } else {
        format!("{:.2} GiB", mib / 1024.0)
    }
}

/// `MemAvailable` of a `/proc/meminfo` text, in bytes.
fn mem_available(meminfo: &str) -> Option<u64> {
    let line = meminfo.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib.saturating_mul(1024))
}

/// A control group's headroom from the texts of its limit, usage and
/// `memory.stat` files: `None` when it sets no limit (`max` in v2; v1
/// writes a huge number). The usage counts the page cache of files the
/// group read or wrote, which the kernel drops before it kills anything, so
/// its inactive part (`inactive_file`, or v1's hierarchical
/// `total_inactive_file`) is not counted as used: the working set, as
/// container runtimes measure it.
fn cgroup_headroom(max: &str, current: &str, stat: &str) -> Option<u64> {
    let max: u64 = max.trim().parse().ok()?;
    // cgroup v1 reports "no limit" as the largest page-aligned i64.
    if max >= 1 << 62 {
        return None;
    }
    let current: u64 = current.trim().parse().ok()?;
    let field = |name: &str| -> Option<u64> {
        stat.lines()
            .find_map(|l| l.strip_prefix(name)?.strip_prefix(' ')?.trim().parse().ok())
    };
    let inactive_file = field("total_inactive_file")
        .or_else(|| field("inactive_file"))
        .unwrap_or(0);
    Some(max.saturating_sub(current.saturating_sub(inactive_file)))
}

/// The directories of the control groups this process is in, and of their
/// ancestors (a limit set on a parent holds its children too), with the
/// names of their limit and usage files, from a `/proc/self/cgroup` text.
fn cgroup_directories(proc_self_cgroup: &str) -> Vec<(PathBuf, &'static str, &'static str)> {
    let mut found = Vec::new();
    for line in proc_self_cgroup.lines() {
        // hierarchy-id:controllers:path
        let mut fields = line.splitn(3, ':');
        let (Some(id), Some(controllers), Some(path)) =
            (fields.next(), fields.next(), fields.next())
        else {
            continue;
        };
        let (root, max_file, current_file) = if id == "0" && controllers.is_empty() {
            ("/sys/fs/cgroup", "memory.max", "memory.current")
        } else if controllers.split(',').any(|c| c == "memory") {
            (
                "/sys/fs/cgroup/memory",
                "memory.limit_in_bytes",
                "memory.usage_in_bytes",
            )
        } else {
            continue;
        };
        let mut directory = Path::new(root).join(path.trim_start_matches('/'));
        loop {
            found.push((directory.clone(), max_file, current_file));
            if directory == Path::new(root) || !directory.pop() {
                break;
            }
        }
    }
    found
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_address_space_limit_counts_half_of_what_the_arenas_leave() {
        // statm: size resident shared text lib data dt, in pages.
        let (gib, arenas) = (1u64 << 30, 3 * ARENA_RESERVATION);
        let statm = "1000 200 50 10 0 300 0\n";
        assert_eq!(
            address_space_left(gib, statm, 4096, 2),
            (gib - 4_096_000 - arenas) / 2
        );
        assert_eq!(address_space_left(1000, statm, 4096, 2), 0);
        assert_eq!(
            address_space_left(gib, "", 4096, 0),
            (gib - ARENA_RESERVATION) / 2
        );
    }

    #[test]
    fn mem_available_is_read_in_kib() {
        let text = "MemTotal:       24542004 kB\nMemFree:        23000000 kB\n\
                    MemAvailable:   23657440 kB\nBuffers: 1 kB\n";
        assert_eq!(mem_available(text), Some(23_657_440 * 1024));
        assert_eq!(mem_available("MemTotal: 5 kB\n"), None);
    }

    #[test]
    fn cgroup_limits_and_their_absence() {
        assert_eq!(cgroup_headroom("max\n", "123\n", ""), None);
        assert_eq!(cgroup_headroom("9223372036854771712\n", "5", ""), None);
        assert_eq!(cgroup_headroom("1000\n", "300\n", ""), Some(700));
        // Usage above the limit (reclaim lags): no headroom, not an underflow.
        assert_eq!(cgroup_headroom("1000", "1200", ""), Some(0));
        // The inactive file cache is reclaimable: v2, then v1's hierarchical
        // figure, which wins over the group's own.
        let v2 = "anon 100\nfile 400\nactive_file 150\ninactive_file 250\n";
        assert_eq!(cgroup_headroom("1000", "600", v2), Some(650));
        let v1 = "cache 400\ninactive_file 100\ntotal_inactive_file 300\n";
        assert_eq!(cgroup_headroom("1000", "600", v1), Some(700));
        // More cache than usage (counters read at different moments).
        assert_eq!(cgroup_headroom("1000", "200", v2), Some(1000));
    }

    #[test]
    fn cgroup_paths_include_every_ancestor() {
        let v2 = cgroup_directories("0::/user.slice/job_42/step_0\n");
        let dirs: Vec<String> = v2.iter().map(|d| d.0.display().to_string()).collect();
        assert_eq!(
            dirs,
            [
                "/sys/fs/cgroup/user.slice/job_42/step_0",
                "/sys/fs/cgroup/user.slice/job_42",
                "/sys/fs/cgroup/user.slice",
                "/sys/fs/cgroup",
            ]
        );
        assert!(v2.iter().all(|d| d.1 == "memory.max"));
        let v1 = cgroup_directories("12:cpu,cpuacct:/a\n7:memory:/slurm/uid_1\n");
        assert_eq!(v1.len(), 3);
        assert_eq!(v1[0].0, Path::new("/sys/fs/cgroup/memory/slurm/uid_1"));
        assert_eq!(v1[0].1, "memory.limit_in_bytes");
        assert_eq!(cgroup_directories("0::/\n").len(), 1);
    }

    #[test]
    fn this_machine_reports_some_memory() {
        if cfg!(target_os = "linux") {
            let m = available_memory().expect("/proc/meminfo is readable on Linux");
            assert!(m.bytes > 0, "{m:?}");
        }
    }
}
