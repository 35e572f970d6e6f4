//! Step 2 of the rasteriser: the visible splats sorted by view depth once (a stable radix sort, so ties keep input
//! order), then scattered into per-tile lists, which are therefore front to back.

use rayon::prelude::*;

/// Stable LSD radix sort of `(key << 32 | value)` words by their high 32 bits.
pub(crate) fn radix_sort_by_high(words: &mut Vec<u64>, scratch: &mut Vec<u64>) {
    scratch.clear();
    scratch.resize(words.len(), 0);
    for pass in 0..4 {
        let shift = 32 + pass * 8;
        let mut counts = [0usize; 256];
        for w in words.iter() {
            counts[((w >> shift) & 0xff) as usize] += 1;
        }
        if counts.contains(&words.len()) {
            continue;
        }
        let mut sum = 0;
        for c in counts.iter_mut() {
            let n = *c;
            *c = sum;
            sum += n;
        }
        for &w in words.iter() {
            let d = ((w >> shift) & 0xff) as usize;
            scratch[counts[d]] = w;
            counts[d] += 1;
        }
        std::mem::swap(words, scratch);
    }
}

/// A raw pointer that may be shared across rayon tasks which write provably disjoint elements.
#[derive(Clone, Copy)]
struct DisjointWrites(*mut u32);
// SAFETY: only used by `bin_by_tile`, whose tasks write disjoint index ranges.
unsafe impl Send for DisjointWrites {}
// SAFETY: as above; no task reads what another writes.
unsafe impl Sync for DisjointWrites {}

impl DisjointWrites {
    /// # Safety
    /// `i` must be in bounds of the buffer and written by one task only.
    unsafe fn at(self, i: usize) -> *mut u32 {
        // SAFETY: guaranteed by the caller.
        unsafe { self.0.add(i) }
    }
}

/// Per-tile lists (CSR: `offsets[t]..offsets[t+1]` of `entries`) of the splats whose rectangles cover each tile, in
/// the order of `rects` (depth order), each entry the splat's id: the low 32 bits of its word in `order` (`rects[k]`
/// is the rectangle of splat `order[k]`), so blending reads the projected splats where they are instead of a sorted
/// copy. Counting and filling run in parallel over contiguous chunks of splats; chunk `c`'s entries of tile `t` go
/// after those of chunks `< c`, so every list keeps the depth order.
pub(crate) fn bin_by_tile(rects: &[[u16; 4]], order: &[u64], tiles: (u32, u32), offsets: &mut Vec<u32>, entries: &mut Vec<u32>) -> usize {
    let n_tiles = tiles.0 as usize * tiles.1 as usize;
    let chunk_len = rects.len().div_ceil(4 * rayon::current_num_threads()).max(4096);
    let chunks: Vec<&[[u16; 4]]> = rects.chunks(chunk_len).collect();
    let each_tile = |r: &[u16; 4], f: &mut dyn FnMut(usize)| {
        for ty in r[1]..r[3] {
            let row = ty as usize * tiles.0 as usize;
            for tx in r[0]..r[2] {
                f(row + tx as usize);
            }
        }
    };
    let mut counts: Vec<Vec<u32>> = chunks
        .par_iter()
        .map(|chunk| {
            let mut c = vec![0u32; n_tiles];
            for r in chunk.iter() {
                each_tile(r, &mut |t| c[t] += 1);
            }
            c
        })
        .collect();
    offsets.clear();
    offsets.resize(n_tiles + 1, 0);
    let mut total = 0u32;
    for t in 0..n_tiles {
        offsets[t] = total;
        for c in counts.iter_mut() {
            let n = c[t];
            c[t] = total; // becomes this chunk's write cursor for tile t
            total += n;
        }
    }
    offsets[n_tiles] = total;
    entries.clear();
    entries.resize(total as usize, 0);
    let out = DisjointWrites(entries.as_mut_ptr());
    chunks.par_iter().zip(counts.par_iter_mut()).enumerate().for_each(|(ci, (chunk, cursor))| {
        for (j, r) in chunk.iter().enumerate() {
            let g = (order[ci * chunk_len + j] & 0xffff_ffff) as u32;
            each_tile(r, &mut |t| {
                // SAFETY: cursor[t] walks this chunk's own range of tile t's list, which no other chunk writes, and
                // stays below `total` (the length of `entries`).
                unsafe { *out.at(cursor[t] as usize) = g };
                cursor[t] += 1;
            });
        }
    });
    total as usize
}
