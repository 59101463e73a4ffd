//! A sequence lock: the latest value of a `Copy` struct, shared between threads, whose writer
//! never waits for a reader.
//!
//! `crossbeam`'s `AtomicCell` is lock-free only for values that fit an atomic word. For the
//! structs the control loop publishes (its state, its setpoints, a DAQ snapshot) it falls back
//! to a global table of locks that every such cell shares, and a reader whose optimistic read
//! fails takes the write lock, so the 500 Hz loop could spin behind a preempted HTTP handler.
//! Here each cell has its own sequence number:
//! - a writer makes it odd, writes, and makes it even again; writers exclude each other on it,
//!   and in this program every cell has one writer (or writers serialised by their own mutex),
//!   so a store never waits;
//! - a reader copies the value and keeps the copy only if the number was even and did not
//!   change meanwhile; otherwise it reads again. A reader never blocks the writer.
//!
//! The crate denies `unsafe` everywhere but here (and the real-time setup in the server's
//! `control::rt`): the three blocks below are the whole of it.
#![allow(unsafe_code)]

use std::cell::UnsafeCell;
use std::mem::MaybeUninit;
use std::sync::atomic::{fence, AtomicUsize, Ordering};

pub struct SeqLock<T> {
    seq: AtomicUsize,
    value: UnsafeCell<T>,
}

// SAFETY: a reader only ever keeps a copy that no write overlapped (the sequence number checks
// it), and writers exclude each other through the sequence number, so sharing the cell between
// threads is as safe as sending the `Copy` value itself.
unsafe impl<T: Copy + Send> Sync for SeqLock<T> {}

impl<T: Copy> SeqLock<T> {
    pub const fn new(value: T) -> Self {
        Self {
            seq: AtomicUsize::new(0),
            value: UnsafeCell::new(value),
        }
    }

    /// The latest value stored.
    pub fn load(&self) -> T {
        loop {
            let before = self.seq.load(Ordering::Acquire);
            if before & 1 == 0 {
                // SAFETY: the read may race with a writer, so it is taken as possibly
                // uninitialised bytes; it is turned into a `T` only once the unchanged, even
                // sequence number proves no write overlapped it.
                let copy = unsafe { std::ptr::read_volatile(self.value.get().cast::<MaybeUninit<T>>()) };
                fence(Ordering::Acquire);
                if self.seq.load(Ordering::Relaxed) == before {
                    // SAFETY: see above: the copy is a whole value written by one store.
                    return unsafe { copy.assume_init() };
                }
            }
            std::hint::spin_loop();
        }
    }

    /// Replaces the value. Waits only for another writer that is mid-store.
    pub fn store(&self, value: T) {
        let mut seq = self.seq.load(Ordering::Relaxed);
        loop {
            if seq & 1 == 0 {
                match self
                    .seq
                    .compare_exchange_weak(seq, seq.wrapping_add(1), Ordering::Acquire, Ordering::Relaxed)
                {
                    Ok(_) => break,
                    Err(now) => seq = now,
                }
            } else {
                std::hint::spin_loop();
                seq = self.seq.load(Ordering::Relaxed);
            }
        }
        fence(Ordering::Release);
        // SAFETY: the odd sequence number makes this the only writer; readers discard any copy
        // this write overlaps.
        unsafe { std::ptr::write_volatile(self.value.get(), value) };
        self.seq.store(seq.wrapping_add(2), Ordering::Release);
    }
}

impl<T: Copy + Default> Default for SeqLock<T> {
    fn default() -> Self {
        Self::new(T::default())
    }
}

impl<T: Copy + std::fmt::Debug> std::fmt::Debug for SeqLock<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_tuple("SeqLock").field(&self.load()).finish()
    }
}

#[cfg(test)]
mod tests {
    use super::SeqLock;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;

    /// A value whose words must always agree: a torn read shows as a mismatch.
    #[derive(Clone, Copy)]
    struct Words([u64; 16]);

    #[test]
    fn readers_never_see_a_torn_value() {
        use std::sync::atomic::AtomicU64;
        let cell = Arc::new(SeqLock::new(Words([0; 16])));
        let done = Arc::new(AtomicBool::new(false));
        // Each reader's reads so far: the writer goes on until both have read while it wrote
        // (on a busy machine a reader may not run at all during a fixed number of stores).
        let counts: Arc<[AtomicU64; 2]> = Arc::new([AtomicU64::new(0), AtomicU64::new(0)]);
        let readers: Vec<_> = (0..2)
            .map(|k| {
                let (cell, done, counts) = (cell.clone(), done.clone(), counts.clone());
                std::thread::spawn(move || {
                    let mut last = 0;
                    while !done.load(Ordering::Relaxed) {
                        let Words(w) = cell.load();
                        assert!(w.iter().all(|x| *x == w[0]), "torn read: {w:?}");
                        assert!(w[0] >= last, "went back in time: {} after {last}", w[0]);
                        last = w[0];
                        counts[k].fetch_add(1, Ordering::Relaxed);
                    }
                })
            })
            .collect();
        let read_enough = || counts.iter().all(|c| c.load(Ordering::Relaxed) >= 1_000);
        let mut i = 0u64;
        // At least 200 000 stores; at most 100 million (seconds), should a reader never run.
        while (i < 200_000 || !read_enough()) && i < 100_000_000 {
            i += 1;
            cell.store(Words([i; 16]));
        }
        done.store(true, Ordering::Relaxed);
        for r in readers {
            r.join().unwrap();
        }
        assert!(
            read_enough(),
            "the readers read {:?} times while the writer stored {i} values",
            counts.iter().map(|c| c.load(Ordering::Relaxed)).collect::<Vec<_>>()
        );
        assert_eq!(cell.load().0, [i; 16]);
    }

    #[test]
    fn concurrent_writers_each_store_whole_values() {
        let cell = Arc::new(SeqLock::new(Words([0; 16])));
        let writers: Vec<_> = (1..=2u64)
            .map(|k| {
                let cell = cell.clone();
                std::thread::spawn(move || {
                    for i in 0..50_000u64 {
                        cell.store(Words([k * 1_000_000 + i; 16]));
                        let Words(w) = cell.load();
                        assert!(w.iter().all(|x| *x == w[0]));
                    }
                })
            })
            .collect();
        for w in writers {
            w.join().unwrap();
        }
        let Words(w) = cell.load();
        assert!(w.iter().all(|x| *x == w[0]) && w[0] % 1_000_000 == 49_999);
    }
}
