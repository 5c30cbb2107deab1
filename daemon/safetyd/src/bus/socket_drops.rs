//! Datagrams the kernel dropped on this process's UDP sockets because their receive buffer was
//! full, reported as `monitor_stats_t.udp_datagrams_dropped`.

use std::collections::HashSet;
use std::path::Path;

/// Total kernel drops on this process's UDP sockets but `except` (the bus witness's own socket,
/// [`crate::bus`]); 0 where `/proc` is not readable.
///
/// This is the one loss below the daemon that no LCM handler ever sees (a dropped fragment loses
/// its whole message inside liblcm). The receive thread reads it about once a second: the `drops`
/// column of `/proc/self/net/udp` and `udp6`, for the socket inodes among `/proc/self/fd`.
pub fn udp_drops_of_this_process(except: Option<u64>) -> u64 {
    let mut inodes = socket_inodes(Path::new("/proc/self/fd"));
    if let Some(inode) = except {
        inodes.remove(&inode);
    }
    udp_drops_of_inodes(&inodes)
}

/// Kernel drops on the UDP socket with `inode` (0 if it is not found).
pub fn udp_drops_of_inode(inode: u64) -> u64 {
    udp_drops_of_inodes(&[inode].into_iter().collect())
}

/// Kernel drops on the UDP sockets with these inodes, from `/proc/self/net/udp` and `udp6`.
fn udp_drops_of_inodes(inodes: &HashSet<u64>) -> u64 {
    if inodes.is_empty() {
        return 0;
    }
    ["/proc/self/net/udp", "/proc/self/net/udp6"]
        .iter()
        .filter_map(|p| std::fs::read_to_string(p).ok())
        .map(|text| drops_of(&text, inodes))
        .sum()
}

/// The inode of the socket (or any file) open as `fd`; 0 if `fstat` fails.
pub fn inode_of(fd: std::os::fd::RawFd) -> u64 {
    // SAFETY: fstat into a zeroed local; an invalid descriptor only makes it fail.
    unsafe {
        let mut st: libc::stat = std::mem::zeroed();
        if libc::fstat(fd, &mut st) == 0 {
            st.st_ino
        } else {
            0
        }
    }
}

/// Inodes of the sockets open in `fd_dir` (symlinks `socket:[N]`).
fn socket_inodes(fd_dir: &Path) -> HashSet<u64> {
    let Ok(dir) = std::fs::read_dir(fd_dir) else {
        return HashSet::new();
    };
    dir.filter_map(Result::ok)
        .filter_map(|e| std::fs::read_link(e.path()).ok())
        .filter_map(|target| {
            let t = target.to_str()?;
            t.strip_prefix("socket:[")?.strip_suffix(']')?.parse().ok()
        })
        .collect()
}

/// Sum of the `drops` column of a `/proc/net/udp` table over the rows whose inode is in
/// `inodes`. Columns: sl local rem st tx:rx tr:tm retrnsmt uid timeout inode ref pointer drops.
pub fn drops_of(table: &str, inodes: &HashSet<u64>) -> u64 {
    table
        .lines()
        .skip(1)
        .filter_map(|line| {
            let cols: Vec<&str> = line.split_whitespace().collect();
            let inode: u64 = cols.get(9)?.parse().ok()?;
            let drops: u64 = cols.get(12)?.parse().ok()?;
            inodes.contains(&inode).then_some(drops)
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    const TABLE: &str = "   sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid  timeout inode ref pointer drops
 1104: 434CFFEF:1DF3 00000000:0000 07 00000000:00000000 00:00000000 00000000     0        0 51234 2 0000000000000000 171
 1105: 0100007F:A1B2 00000000:0000 07 00000000:00000000 00:00000000 00000000     0        0 51235 2 0000000000000000 0
 2001: 00000000:0044 00000000:0000 07 00000000:00000000 00:00000000 00000000     0        0 9999 2 0000000000000000 42
";

    #[test]
    fn only_this_process_sockets_are_summed() {
        let mine: HashSet<u64> = [51234, 51235].into_iter().collect();
        assert_eq!(drops_of(TABLE, &mine), 171);
        assert_eq!(drops_of(TABLE, &HashSet::new()), 0);
        assert_eq!(drops_of("header only\n", &mine), 0);
        assert_eq!(drops_of("h\n garbage line\n", &mine), 0);
    }

    #[test]
    fn a_socket_of_this_process_is_found() {
        let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        assert!(!socket_inodes(Path::new("/proc/self/fd")).is_empty());
        drop(s);
    }

    #[test]
    fn a_full_receive_buffer_is_counted() {
        use std::os::fd::AsRawFd;
        let rx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        // The smallest receive buffer the kernel allows; never read from it.
        let one: libc::c_int = 1;
        // SAFETY: valid socket fd and option pointer of the right size.
        unsafe {
            libc::setsockopt(
                rx.as_raw_fd(),
                libc::SOL_SOCKET,
                libc::SO_RCVBUF,
                &one as *const libc::c_int as *const libc::c_void,
                std::mem::size_of::<libc::c_int>() as libc::socklen_t,
            );
        }
        let tx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let payload = [0u8; 1200];
        for _ in 0..200 {
            let _ = tx.send_to(&payload, rx.local_addr().unwrap());
        }
        let inode = inode_of(rx.as_raw_fd());
        let mine = udp_drops_of_inode(inode);
        assert!(mine > 0);
        // Other tests' sockets drop, open and close at the same time: compare a snapshot in
        // which the others' share did not change while it was read.
        let consistent = (0..50).find_map(|_| {
            let before = udp_drops_of_this_process(Some(inode));
            let all = udp_drops_of_this_process(None);
            let after = udp_drops_of_this_process(Some(inode));
            (before == after).then_some((all, after))
        });
        let (all, without) = consistent.expect("a quiet moment among 50 reads");
        assert_eq!(all - without, mine, "{without} of {all}");
    }
}
