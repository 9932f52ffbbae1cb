//! Puts items that arrive out of order (samples from several workers, each on its own shard) back
//! into index order, so that the Rerun recording's chunks are written in `sample` order: the viewer
//! and `rerun rrd stats` then see sorted timelines. Items wait until every item with a smaller
//! index that this run will produce has arrived; at most the shards in flight are held.

use std::collections::BTreeMap;

/// A reorder buffer over the indices this run will produce.
pub struct InOrder<T> {
    /// Every index expected, ascending.
    expected: Vec<u64>,
    /// Position in `expected` of the next index to release.
    next: usize,
    waiting: BTreeMap<u64, T>,
}

impl<T> InOrder<T> {
    /// `expected`: the indices that will arrive (any order, no duplicates).
    pub fn new(mut expected: Vec<u64>) -> Self {
        expected.sort_unstable();
        Self {
            expected,
            next: 0,
            waiting: BTreeMap::new(),
        }
    }

    /// Takes item `index`; returns the items now in order (possibly none), ascending.
    pub fn push(&mut self, index: u64, item: T) -> Vec<T> {
        self.waiting.insert(index, item);
        let mut out = Vec::new();
        while let Some(&want) = self.expected.get(self.next) {
            match self.waiting.remove(&want) {
                Some(item) => {
                    out.push(item);
                    self.next += 1;
                }
                None => break,
            }
        }
        out
    }

    /// Everything still held, ascending (at the end of a run, also one cut short).
    pub fn drain(&mut self) -> Vec<T> {
        std::mem::take(&mut self.waiting).into_values().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_shards_interleaved_come_out_in_index_order() {
        // Shard 0 = 0..3 and shard 1 = 3..6 produced at the same time by two workers.
        let mut b = InOrder::new((0..6).collect());
        let mut out = Vec::new();
        for i in [3, 0, 4, 1, 5, 2] {
            out.extend(b.push(i, i));
        }
        assert_eq!(out, vec![0, 1, 2, 3, 4, 5]);
        assert!(b.drain().is_empty());
    }

    #[test]
    fn indices_not_produced_by_this_run_are_not_waited_for() {
        // Resume or `--shard K/N`: only shards 1 and 3 (indices 10..20 and 30..40) are made here.
        let expected: Vec<u64> = (10..20).chain(30..40).collect();
        let mut b = InOrder::new(expected);
        assert_eq!(b.push(30, 30), Vec::<u64>::new());
        assert_eq!(b.push(10, 10), vec![10]);
        for i in 11..20 {
            assert_eq!(b.push(i, i), if i == 19 { vec![19, 30] } else { vec![i] });
        }
    }

    #[test]
    fn a_run_cut_short_still_releases_what_it_holds_in_order() {
        let mut b = InOrder::new((0..6).collect());
        assert!(b.push(5, 5).is_empty());
        assert!(b.push(3, 3).is_empty());
        assert_eq!(b.drain(), vec![3, 5]);
    }
}
