//! `f` over a slice on several threads, results in the slice's order: each worker takes the
//! next unclaimed index (an atomic counter), so uneven items (images of different cost) keep
//! every thread busy. Scoped threads: `f` may borrow from the caller.

use std::sync::atomic::{AtomicUsize, Ordering};

/// `items.iter().map(f).collect()` on `threads` threads (0: one per core; never more than
/// items). A panicking `f` panics the caller with `what` in the message.
pub fn map_in_order<T: Sync, R: Send>(items: &[T], threads: usize, what: &str, f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let threads = match threads {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        n => n,
    }
    .clamp(1, items.len().max(1));
    let next = AtomicUsize::new(0);
    let mut out: Vec<(usize, R)> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(item) = items.get(i) else { break };
                        mine.push((i, f(item)));
                    }
                    mine
                })
            })
            .collect();
        workers.into_iter().flat_map(|w| w.join().unwrap_or_else(|_| panic!("a {what} worker panicked"))).collect()
    });
    out.sort_by_key(|r| r.0);
    out.into_iter().map(|r| r.1).collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn results_keep_the_input_order() {
        let items: Vec<u64> = (0..1000).collect();
        for threads in [0, 1, 3, 5000] {
            assert_eq!(
                super::map_in_order(&items, threads, "test", |&x| x * x),
                items.iter().map(|x| x * x).collect::<Vec<_>>()
            );
        }
        assert!(super::map_in_order(&[] as &[u8], 0, "test", |&x| x).is_empty());
    }
}
