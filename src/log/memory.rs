//! Room for a log's decoded columns: grown by doubling like any `Vec`, but asking the kernel
//! to back each grown buffer with transparent huge pages. A 5 h log decodes to ~130 MB; in
//! 4 KiB pages that is 32 000 first-touch faults, which on a virtual machine cost more than
//! parsing the binary log (`recal bench --parse-only` shows the binary rows).

/// The first room made: a 5.8 h log at 100 Hz, so that most logs never move. Only address
/// space until written (the kernel maps pages as they are touched), so a short log costs no
/// more memory than its values.
pub const FIRST_ROOM_VALUES: usize = 1 << 21;

/// Makes room in `v` for `additional` more values: at least doubling its capacity when it
/// grows, then advising huge pages for the new buffer.
pub fn reserve_huge<T>(v: &mut Vec<T>, additional: usize) {
    if v.capacity() - v.len() >= additional {
        return;
    }
    // A new buffer, advised before anything touches it (pages already faulted in stay small),
    // and the values moved over: what `realloc` would do, minus the hint it cannot give.
    let capacity = (v.len() + additional)
        .max(2 * v.capacity())
        .max(FIRST_ROOM_VALUES);
    let mut grown: Vec<T> = Vec::with_capacity(capacity);
    advise_huge_pages(grown.as_ptr().addr(), capacity * size_of::<T>());
    grown.append(v);
    *v = grown;
}

/// Asks for huge pages on the 2 MiB-aligned part of `[addr, addr + len)`; only a hint: the
/// kernel may decline (THP `never`), and nothing else changes.
#[cfg(target_os = "linux")]
#[allow(unsafe_code)]
fn advise_huge_pages(addr: usize, len: usize) {
    const HUGE: usize = 2 << 20;
    let start = addr.next_multiple_of(HUGE);
    let end = (addr + len) / HUGE * HUGE;
    if end <= start {
        return;
    }
    // SAFETY: MADV_HUGEPAGE changes only how the kernel backs the pages of the range, never
    // their contents or whether they are mapped; the range lies inside the live allocation
    // of the caller's `Vec`, so no other object's memory is touched. A failure is ignored:
    // the pages are then simply small.
    unsafe {
        libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE);
    }
}

#[cfg(not(target_os = "linux"))]
fn advise_huge_pages(_addr: usize, _len: usize) {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn growth_doubles_and_keeps_the_values() {
        let mut v: Vec<u64> = (0..10).collect();
        v.shrink_to_fit();
        reserve_huge(&mut v, 1);
        assert!(v.capacity() >= 20, "{}", v.capacity());
        reserve_huge(&mut v, 5_000_000);
        assert!(v.capacity() >= 5_000_010);
        let cap = v.capacity();
        v.extend(10..5_000_010);
        assert_eq!(v.capacity(), cap, "the room was made in one step");
        assert!(v.iter().copied().eq(0..5_000_010));
    }
}
