//! Stage 5: the sequence search (OpenSeqSLAM `doFindMatches.m`).
//!
//! For a query frame N (1-based in OpenSeqSLAM, 0-based here) the search looks at the `ds + 1`
//! query columns `N - ds/2 ..= N + ds/2` (centred, so the first and last `ds/2` queries have no
//! match), after rounding ds up to even (`ds = ds + mod(ds, 2)`). The velocities are the MATLAB
//! colon `vmin*ds : 1 : vmax*ds` divided by ds, and a trajectory that starts at reference row s
//! passes row `s + floor(t * v)` at step t = 0..ds. A row of infinite cost is appended below the
//! last reference frame, so trajectories running off the end cost infinity (`[DD; inf(1, m)]`).
//! `score(s) = min_v sum_t DD'(min(s + floor(t v), n), x(t))` for s = 0..=n; NaN sums are ignored
//! by the minimum, as MATLAB's `min` does. The match is the best start; the uniqueness ratio is
//! the best score over the best score outside the rows `best - Rwindow/2 ..= best + Rwindow/2`;
//! lower is more distinctive, and a match is accepted when the ratio is at most the threshold.
//!
//! The K best sequence candidates (`search.candidates`, default
//! [`crate::params::DEFAULT_CANDIDATES`]) are distinct places taken greedily: the best start
//! (the match), then the best start outside its uniqueness window `best - Rwindow/2 ..= best +
//! Rwindow/2` (the rows OpenSeqSLAM's uniqueness test excludes around it), then the best
//! outside both windows, and so on (non-maximum suppression with the exclusion radius); only
//! finite scores after the first. This is semseq's addition, not OpenSeqSLAM's, for Recall@K
//! ([`crate::evaluate::recall_at_k`]).
//!
//! [`search`] computes exactly what [`search_naive`] does, bit for bit, faster: the velocities
//! share the partial sums of their common first offsets (a trie over the offset sequences), and
//! blocks of 16 consecutive starts keep every sum in registers (AVX2 where the CPU has it, see
//! [`SearchKernel`]) instead of streaming over all starts once per term and velocity.

use rayon::prelude::*;

use crate::params::{ReportedIndex, SearchParams};
use crate::types::{Candidate, Match, Matrix};

/// The matches of a search and, per query, its best sequence candidates.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Searched {
    /// One match per query, in query order.
    pub matches: Vec<Match>,
    /// Per query (in the order of `matches`), at most `search.candidates` candidates, best first:
    /// the first is the match's start (same reference index) whenever the match has a
    /// reference index; empty where it has none.
    pub candidates: Vec<Vec<Candidate>>,
}

impl FromIterator<(Match, Vec<Candidate>)> for Searched {
    fn from_iter<I: IntoIterator<Item = (Match, Vec<Candidate>)>>(iter: I) -> Self {
        let (matches, candidates) = iter.into_iter().unzip();
        Searched { matches, candidates }
    }
}

/// A query's match before OpenSeqSLAM's global shift: the best start's sum and the best sum
/// outside its uniqueness window, both of unshifted terms (see [`Unshifted`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawMatch {
    /// 0-based index of the query frame.
    pub query_index: usize,
    /// The reference index the best start reports ([`Match::reference_index`]).
    pub reference_index: Option<usize>,
    /// `(best, second)`: the best start's sum and the best outside its window (`None` if every
    /// start is in the window or NaN); `None` where the search is undefined.
    pub sums: Option<(f64, Option<f64>)>,
}

/// A search on the z-scores before OpenSeqSLAM's global shift `DD - min(DD(:))`
/// (`doContrastEnhancement.m`), as the streaming mode and sharded runs compute it, knowing the
/// minimum only once every query column has been seen.
///
/// Every trajectory sums `ds + 1` terms (one per query column, `doFindMatches.m`; a term of
/// the infinite row makes the sum infinite whatever the shift), so a sum of shifted terms is
/// the sum of the unshifted ones minus `(ds + 1) x min`: [`Unshifted::shifted`] subtracts it
/// from the best sum, the second best and every candidate's, and only then takes the ratio and
/// the threshold. The starts are ranked on the unshifted sums (the same order in exact
/// arithmetic). A whole-matrix run does the same, so both give the same bits.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Unshifted {
    /// One per query, in query order.
    pub matches: Vec<RawMatch>,
    /// Per query, its candidates with unshifted sums as scores.
    pub candidates: Vec<Vec<Candidate>>,
}

impl Unshifted {
    /// The matches and candidates after the global shift `shift` (the minimum z-score, or 0:
    /// [`crate::enhance::shift_of`]): ratio `(best - k shift) / (second - k shift)` with k =
    /// ds + 1 terms per trajectory, accepted at most `params.threshold`; every candidate's
    /// score `sum - k shift`. With `shift` 0 the sums are the scores unchanged.
    pub fn shifted(self, shift: f64, params: &SearchParams) -> Searched {
        let k = (effective_ds(params.ds) + 1) as f64;
        let total = k * shift;
        let matches = self
            .matches
            .iter()
            .map(|m| {
                let score = m
                    .sums
                    .and_then(|(best, second)| second.map(|s2| (best - total) / (s2 - total)))
                    .filter(|r| !r.is_nan());
                Match {
                    query_index: m.query_index,
                    reference_index: m.sums.and(m.reference_index),
                    score,
                    accepted: score.is_some_and(|r| r <= params.threshold),
                }
            })
            .collect();
        let candidates = self
            .candidates
            .into_iter()
            .map(|list| {
                list.into_iter()
                    .map(|c| Candidate { reference_index: c.reference_index, score: c.score - total })
                    .collect()
            })
            .collect();
        Searched { matches, candidates }
    }

    /// Append another block of queries (the next in query order).
    pub fn extend(&mut self, other: Unshifted) {
        self.matches.extend(other.matches);
        self.candidates.extend(other.candidates);
    }
}

/// The sequence length OpenSeqSLAM actually uses: ds rounded up to even.
pub fn effective_ds(ds: usize) -> usize {
    ds + ds % 2
}

/// The velocities `(vmin*ds : vmax*ds) / ds` (MATLAB colon with step 1, including its
/// tolerance on the end point).
pub fn velocities(params: &SearchParams) -> Vec<f64> {
    let ds = effective_ds(params.ds) as f64;
    let (a, b) = (params.vmin * ds, params.vmax * ds);
    // MATLAB's colon counts floor((b - a) / step + tol) + 1 elements, tol a few eps of the range.
    let count = ((b - a) + 4.0 * f64::EPSILON * a.abs().max(b.abs())).floor() as usize + 1;
    (0..count).map(|k| (a + k as f64) / ds).collect()
}

/// Row offsets `floor(t * v)` for t = 0..=ds, one row of `ds + 1` per velocity.
pub fn trajectory_offsets(params: &SearchParams) -> Vec<Vec<usize>> {
    let ds = effective_ds(params.ds);
    velocities(params).iter().map(|&v| (0..=ds).map(|t| (t as f64 * v).floor() as usize).collect()).collect()
}

/// The best of a slice, MATLAB style: NaN ignored, first index on ties; `None` if all NaN.
fn argmin(values: impl Iterator<Item = (usize, f64)>) -> Option<(usize, f64)> {
    let mut best: Option<(usize, f64)> = None;
    for (i, v) in values {
        if v.is_nan() {
            continue;
        }
        if best.is_none_or(|(_, b)| v < b) {
            best = Some((i, v));
        }
    }
    best
}

/// The smallest non-NaN value of `values`, `None` if all are NaN, in eight independent lanes
/// (vectorised): the value [`argmin`] finds, up to the sign of a zero, which [`first_argmin`]
/// settles by looking the value up.
fn min_ignoring_nan(values: &[f64]) -> Option<f64> {
    let min = lane_min(values);
    // Still +inf: every value is inf or NaN; the minimum is inf if any is not NaN.
    (min < f64::INFINITY || values.iter().any(|v| !v.is_nan())).then_some(min)
}

/// `v < a ? v : a`: NaN and +inf never replace `a` (`minpd`).
fn lower(a: f64, v: f64) -> f64 {
    if v < a {
        v
    } else {
        a
    }
}

/// The smallest value of `values` by [`lower`] from +inf, in eight independent lanes
/// (vectorised): +inf when no value is finite or -inf.
fn lane_min(values: &[f64]) -> f64 {
    const L: usize = 8;
    let mut m = [f64::INFINITY; L];
    let mut chunks = values.chunks_exact(L);
    for c in &mut chunks {
        for l in 0..L {
            m[l] = lower(m[l], c[l]);
        }
    }
    chunks.remainder().iter().chain(&m).fold(f64::INFINITY, |a, &v| lower(a, v))
}

/// [`argmin`] over the concatenation of `parts`, fast: the minimum value first, then the first
/// element equal to it (the first index on ties, as [`argmin`]; the value returned is that
/// element, so even a -0.0 among equal zeros comes out as [`argmin`] gives it).
fn first_argmin(parts: &[&[f64]]) -> Option<(usize, f64)> {
    let min = parts.iter().filter_map(|p| min_ignoring_nan(p)).reduce(lower)?;
    let mut base = 0;
    for p in parts {
        for (i, &v) in p.iter().enumerate() {
            if v == min {
                return Some((base + i, v));
            }
        }
        base += p.len();
    }
    unreachable!("the minimum is one of the values")
}

/// The scores of one query with the minimum of every group of [`Grouped::size`] consecutive
/// starts, from one vectorised pass: the best start, the best outside its uniqueness window and
/// the candidates' bound ([`pool_bound`]) then read the group minima and only the few groups
/// they need, instead of passing over all n + 1 scores once each.
struct Grouped<'a> {
    scores: &'a [f64],
    /// A multiple of 8 (the lanes of the pass) and at least `2 radius + 1` (see [`pool_bound`]).
    size: usize,
    /// Per group, its smallest score by `v < low` from +inf: NaN and +inf never enter, so a
    /// group without a finite score has +inf.
    minima: &'a [f64],
}

/// The group size of [`Grouped`] for the exclusion radius `radius`.
fn group_size(radius: usize) -> usize {
    (2 * radius + 1).next_multiple_of(8)
}

/// The group minima of [`Grouped`] into `minima` ([`lane_min`] of each group).
fn group_minima(scores: &[f64], size: usize, minima: &mut Vec<f64>) {
    debug_assert!(size.is_multiple_of(8));
    minima.clear();
    minima.extend(scores.chunks(size).map(lane_min));
}

impl Grouped<'_> {
    /// [`first_argmin`] of all scores: the first group whose minimum is the smallest, then the
    /// first score in it equal to that minimum (the first such score overall: every earlier
    /// group's minimum is larger). Where no score is finite (every minimum +inf), the plain
    /// [`first_argmin`], which tells inf from NaN.
    fn best(&self) -> Option<(usize, f64)> {
        let min = lane_min(self.minima);
        if min == f64::INFINITY {
            return first_argmin(&[self.scores]);
        }
        let g = self.minima.iter().position(|&v| v == min).expect("the minimum is a group's");
        let group = self.group(g);
        let i = group.iter().position(|&v| v == min).expect("the group holds its minimum");
        Some((g * self.size + i, group[i]))
    }

    /// The scores of group `g` (the last group may be short).
    fn group(&self, g: usize) -> &[f64] {
        &self.scores[g * self.size..((g + 1) * self.size).min(self.scores.len())]
    }

    /// The value [`first_argmin`] gives for the scores outside `lo ..= hi`: the minima of the
    /// groups wholly outside, and the scores outside the window of the groups it meets. When
    /// that is 0 (the sign of the first zero matters) or +inf (inf or NaN), the plain
    /// [`first_argmin`]; any other value equal to the minimum has the minimum's bits.
    fn best_outside(&self, lo: usize, hi: usize) -> Option<f64> {
        let (glo, ghi) = (lo / self.size, hi / self.size);
        let whole = self.minima[..glo].iter().chain(&self.minima[ghi + 1..]);
        let edges = (glo * self.size..lo).chain(hi + 1..((ghi + 1) * self.size).min(self.scores.len()));
        let min = whole.chain(edges.map(|i| &self.scores[i])).fold(f64::INFINITY, |a, &v| lower(a, v));
        if min == 0.0 || min == f64::INFINITY {
            return first_argmin(&[&self.scores[..lo], &self.scores[hi + 1..]]).map(|(_, v)| v);
        }
        Some(min)
    }
}

/// Starts per register block of the fast search: 16 f64 lanes, four AVX2 registers.
const BLOCK: usize = 16;

/// "No parent" / "no save slot" in a [`Plan`].
const NONE: usize = usize::MAX;

/// One addition of a [`Chain`]: the term `D'(s + off, x(t))` of every start s of a block, read
/// from the padded column t.
#[derive(Debug, Clone, Copy)]
struct Step {
    t: usize,
    off: usize,
}

/// Consecutive steps of a chain, after which the partial sum is kept in slot `save` (other
/// chains branch off there), or not ([`NONE`]).
#[derive(Debug, Clone, Copy)]
struct Run {
    steps: (usize, usize),
    save: usize,
}

/// The additions that only one velocity (the smallest velocity of its trie nodes) makes: its
/// sum starts from the saved partial sum `from` (or from 0.0) and adds the steps of `runs` in
/// order.
#[derive(Debug, Clone, Copy)]
struct Chain {
    from: usize,
    runs: (usize, usize),
}

/// The trie over the velocities' offset sequences, cut into chains, built once per search.
///
/// OpenSeqSLAM (`doFindMatches.m`) sums every velocity's trajectory on its own: one row of
/// offsets per velocity (`idx_add`), for each start the sum of every row, then their `min`. But
/// the offsets `floor(t v)` of neighbouring velocities agree for small t, and sums that agree
/// on their first terms agree on their first partial sums (the same f64 additions in the same
/// order from 0.0). So the velocities form a trie: the velocities whose offsets agree for
/// t = 0..T share one node per level up to T. Every node gets the smallest velocity through it
/// as representative; the nodes of one representative form a path from the level where it
/// branched off (a [`Chain`]), and the chain of the representative of its parent is a smaller
/// velocity, computed earlier, which saves its partial sum at the branch point. The chains in
/// order of their velocity end in the distinct full sums, in velocity order: a velocity whose
/// whole sum equals an earlier one's (bit for bit) never changes the minimum, so the minimum
/// over the chains is the minimum over all velocities. With OpenSeqSLAM's defaults (ds = 10,
/// v = 0.8..1.2: five velocities) this is 33 additions per start instead of 55.
#[derive(Debug, Clone)]
struct Plan {
    ds: usize,
    steps: Vec<Step>,
    runs: Vec<Run>,
    chains: Vec<Chain>,
    slots: usize,
    /// The largest offset (offsets are clamped to n: every row from n on is the infinite row).
    max_off: usize,
}

impl Plan {
    fn new(offsets: &[Vec<usize>], ds: usize, n: usize) -> Plan {
        struct Node {
            parent: usize,
            t: usize,
            off: usize,
            rep: usize,
        }
        let mut nodes: Vec<Node> = Vec::new();
        let mut at = vec![NONE; offsets.len()];
        for t in 0..=ds {
            let mut level = std::collections::HashMap::new();
            for (k, off) in offsets.iter().enumerate() {
                let off = off[t].min(n);
                let id = *level.entry((at[k], off)).or_insert_with(|| {
                    nodes.push(Node { parent: at[k], t, off, rep: k });
                    nodes.len() - 1
                });
                at[k] = id;
            }
        }
        // Save slots: the nodes another chain branches off from.
        let mut slot = vec![NONE; nodes.len()];
        let mut slots = 0;
        for i in 0..nodes.len() {
            let p = nodes[i].parent;
            if p != NONE && nodes[p].rep != nodes[i].rep && slot[p] == NONE {
                slot[p] = slots;
                slots += 1;
            }
        }
        let mut by_rep: Vec<Vec<usize>> = vec![Vec::new(); offsets.len()];
        for (i, node) in nodes.iter().enumerate() {
            by_rep[node.rep].push(i);
        }
        let (mut steps, mut runs, mut chains) = (Vec::with_capacity(nodes.len()), Vec::new(), Vec::new());
        for (k, path) in by_rep.iter().enumerate().filter(|(_, p)| !p.is_empty()) {
            let parent = nodes[path[0]].parent;
            debug_assert!(parent == NONE || nodes[parent].rep < k);
            let from = if parent == NONE { NONE } else { slot[parent] };
            let first_run = runs.len();
            let mut start = steps.len();
            for (j, &i) in path.iter().enumerate() {
                steps.push(Step { t: nodes[i].t, off: nodes[i].off });
                if slot[i] != NONE || j + 1 == path.len() {
                    runs.push(Run { steps: (start, steps.len()), save: slot[i] });
                    start = steps.len();
                }
            }
            chains.push(Chain { from, runs: (first_run, runs.len()) });
        }
        let max_off = steps.iter().map(|s| s.off).max().unwrap_or(0);
        Plan { ds, steps, runs, chains, slots, max_off }
    }

    /// Length of a padded column of `n` values: every start of the last (partial) block plus
    /// the largest offset.
    fn padded_len(&self, n: usize) -> usize {
        (n + 1).next_multiple_of(BLOCK) + self.max_off
    }

    /// The starts whose blocks read only rows below n, `0 .. split` (a multiple of
    /// [`BLOCK`]): the kernels read their terms straight from D'; the blocks from `split` on
    /// read OpenSeqSLAM's row of inf too, from padded copies of the columns' tails.
    fn split(&self, n: usize) -> usize {
        n.saturating_sub(self.max_off) / BLOCK * BLOCK
    }
}

/// A kernel of the sequence search. Every kernel gives the same f64 scores bit for bit; they
/// differ only in speed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SearchKernel {
    /// Blocks of 16 starts in plain arrays, vectorised by the compiler for the baseline target.
    Portable,
    /// The same blocks in four `__m256d` registers (x86-64 with AVX2).
    Avx2,
}

impl SearchKernel {
    /// The fastest kernel this CPU runs (runtime CPU detection).
    pub fn detect() -> SearchKernel {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") {
                return SearchKernel::Avx2;
            }
        }
        SearchKernel::Portable
    }

    /// Every kernel this CPU runs, portable first (for tests and benchmarks).
    pub fn available() -> Vec<SearchKernel> {
        let mut k = vec![SearchKernel::Portable];
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") {
                k.push(SearchKernel::Avx2);
            }
        }
        k
    }

    /// The kernel's name in logs and benchmark reports.
    pub fn name(self) -> &'static str {
        match self {
            SearchKernel::Portable => "portable",
            SearchKernel::Avx2 => "avx2 (f64 x 4 ymm)",
        }
    }

    fn supported(self) -> bool {
        SearchKernel::available().contains(&self)
    }
}

/// Scratch of [`search`]: allocated once per rayon job (`map_init`: a few per call and worker),
/// never per query.
#[derive(Default)]
struct Scratch {
    scores: Vec<f64>,
    /// Per step of the plan, where its terms for start 0 are in D' (`Matrix::data`): the
    /// starts before [`Plan::split`] read the query columns where they are (f32, as stored; the
    /// kernels widen each term to f64, exactly, before adding it).
    bases: Vec<usize>,
    /// The tails of the `ds + 1` columns from [`Plan::split`] on, each followed by OpenSeqSLAM's
    /// row of inf (`[DD; inf(1, m)]`) repeated, so that `tail[t][s + off]` is the term
    /// `DD(min(split + s + off, n), c)` for every start of the last blocks.
    tail: Vec<f32>,
    /// Per step, where its terms for start `split` are in `tail`.
    tail_bases: Vec<usize>,
    saved: Vec<[f64; BLOCK]>,
}

impl Scratch {
    /// Point the steps at the columns `first ..= first + ds` of query q, and copy their tails.
    fn load_columns(&mut self, dd: &Matrix, first: usize, plan: &Plan) {
        let (n, width, split) = (dd.n_ref, plan.ds + 1, plan.split(dd.n_ref));
        let len = plan.padded_len(n - split);
        self.tail.clear();
        for c in first..first + width {
            self.tail.extend_from_slice(&dd.column(c)[split..]);
            self.tail.resize((c - first + 1) * len, f32::INFINITY);
        }
        self.bases.clear();
        self.bases.extend(plan.steps.iter().map(|s| (first + s.t) * n + s.off));
        self.tail_bases.clear();
        self.tail_bases.extend(plan.steps.iter().map(|s| s.t * len + s.off));
    }
}

/// Scores of every start row for query `q` into `b.scores[..=n]`.
///
/// In blocks of [`BLOCK`] consecutive starts: each chain of the [`Plan`] keeps its sums for
/// the block in registers and adds its terms in the order t = 0..=ds of the naive sum, from 0.0
/// or from the saved partial sum of the chain it branches off, so every f64 sum is bit-identical
/// to [`search_naive`]'s. The minimum over the chains is taken as `min(sum, best)` from +inf
/// (`sum < best ? sum : best`, `vminpd`): NaN sums never enter, and where the result is
/// finite it is exactly MATLAB's NaN-ignoring minimum. Only a start whose every sum is inf or
/// NaN ends at +inf, where MATLAB's `min` gives inf or NaN: such blocks (the last few starts,
/// whose trajectories all run into the infinite row, and starts whose every trajectory meets a
/// NaN) are redone by [`Blocks::block_exact`].
fn start_scores(kernel: SearchKernel, dd: &Matrix, col0: usize, q: usize, plan: &Plan, b: &mut Scratch) {
    let n = dd.n_ref;
    let first = q - plan.ds / 2 - col0;
    b.load_columns(dd, first, plan);
    b.scores.resize(n + 1, f64::NAN);
    b.saved.resize(plan.slots, [0.0; BLOCK]);
    let split = plan.split(n);
    let (head, tail) = b.scores[..n + 1].split_at_mut(split);
    // The column the next query adds, fetched into L2 block by block while this one is
    // scored (the others are still there from the queries before, when they fit).
    let next = first + plan.ds + 1;
    let ahead = if next < dd.n_query { next * n } else { NONE };
    for (k, scores) in [
        (Blocks { plan, cols: &dd.data, bases: &b.bases, ahead }, head),
        (Blocks { plan, cols: &b.tail, bases: &b.tail_bases, ahead: NONE }, tail),
    ] {
        match kernel {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Avx2` is only used where AVX2 was detected (`search_columns_with`
            // asserts `supported`).
            SearchKernel::Avx2 => unsafe { x86::scores_avx2(&k, &mut b.saved, scores) },
            _ => scores_portable(&k, &mut b.saved, scores),
        }
    }
}

/// What the kernels read: the plan, the padded columns and each step's place in them.
struct Blocks<'a> {
    plan: &'a Plan,
    cols: &'a [f32],
    bases: &'a [usize],
    /// Where in `cols` a column to prefetch starts (the AVX2 kernel), or [`NONE`].
    ahead: usize,
}

impl Blocks<'_> {
    /// The sums of chain `chain` for the block of starts from `s0`, lane by lane.
    #[inline(always)]
    fn chain(&self, chain: &Chain, s0: usize, saved: &mut [[f64; BLOCK]]) -> [f64; BLOCK] {
        let mut acc = if chain.from == NONE { [0.0; BLOCK] } else { saved[chain.from] };
        for run in &self.plan.runs[chain.runs.0..chain.runs.1] {
            for &base in &self.bases[run.steps.0..run.steps.1] {
                let x: &[f32; BLOCK] = self.cols[base + s0..][..BLOCK].try_into().unwrap();
                for l in 0..BLOCK {
                    acc[l] += x[l] as f64;
                }
            }
            if run.save != NONE {
                saved[run.save] = acc;
            }
        }
        acc
    }

    /// One block with MATLAB's `min` literally: NaN ignored, NaN when every sum is NaN.
    fn block_exact(&self, s0: usize, saved: &mut [[f64; BLOCK]]) -> [f64; BLOCK] {
        let mut best = [f64::NAN; BLOCK];
        for chain in &self.plan.chains {
            let acc = self.chain(chain, s0, saved);
            for l in 0..BLOCK {
                if !acc[l].is_nan() && (best[l].is_nan() || acc[l] < best[l]) {
                    best[l] = acc[l];
                }
            }
        }
        best
    }
}

/// Store the lanes of the block at `s0` that are real starts (the last block is partial).
fn store(scores: &mut [f64], s0: usize, best: &[f64; BLOCK]) {
    let m = (scores.len() - s0).min(BLOCK);
    scores[s0..s0 + m].copy_from_slice(&best[..m]);
}

/// The portable kernel: a block of starts as `[f64; BLOCK]`, lane by lane.
fn scores_portable(k: &Blocks, saved: &mut [[f64; BLOCK]], scores: &mut [f64]) {
    for s0 in (0..scores.len()).step_by(BLOCK) {
        let mut best = [f64::INFINITY; BLOCK];
        for chain in &k.plan.chains {
            let acc = k.chain(chain, s0, saved);
            for l in 0..BLOCK {
                best[l] = if acc[l] < best[l] { acc[l] } else { best[l] };
            }
        }
        if best.contains(&f64::INFINITY) {
            best = k.block_exact(s0, saved);
        }
        store(scores, s0, &best);
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use super::{store, Blocks, BLOCK, NONE};

    const V: usize = BLOCK / 4;

    /// [`super::scores_portable`] with the block in four `__m256d`: `vaddpd` is the IEEE double
    /// addition of the scalar code, and `vminpd` is `sum < best ? sum : best`.
    #[target_feature(enable = "avx2")]
    pub(super) fn scores_avx2(k: &Blocks, saved: &mut [[f64; BLOCK]], scores: &mut [f64]) {
        let plan = k.plan;
        // Every load below reads bases[i] + s0 .. + BLOCK with s0 + BLOCK <= (n + 1) rounded
        // up to BLOCK, and bases[i] = slot * len + off with off <= max_off: within cols.
        let blocks_end = scores.len().next_multiple_of(BLOCK);
        assert!(k.bases.len() == plan.steps.len() && k.bases.iter().all(|&b| b + blocks_end <= k.cols.len()));
        assert!(plan.runs.iter().all(|r| r.save == NONE || r.save < saved.len()));
        assert!(plan.runs.iter().all(|r| r.steps.0 <= r.steps.1 && r.steps.1 <= k.bases.len()));
        assert!(plan.chains.iter().all(|c| c.from == NONE || c.from < saved.len()));
        assert!(plan.chains.iter().all(|c| c.runs.0 <= c.runs.1 && c.runs.1 <= plan.runs.len()));
        let cols = k.cols.as_ptr();
        let ahead = k.ahead != NONE && k.ahead + blocks_end <= k.cols.len();
        for s0 in (0..scores.len()).step_by(BLOCK) {
            if ahead {
                // SAFETY: within cols (checked above); a prefetch does not fault anyway.
                unsafe { _mm_prefetch::<_MM_HINT_T1>(cols.add(k.ahead + s0) as *const i8) };
            }
            let mut best = [_mm256_set1_pd(f64::INFINITY); V];
            for chain in &plan.chains {
                let mut acc = [_mm256_setzero_pd(); V];
                if chain.from != NONE {
                    // SAFETY: from < saved.len() (asserted); [f64; BLOCK] holds V vectors.
                    let p = unsafe { saved.get_unchecked(chain.from) }.as_ptr();
                    for (i, a) in acc.iter_mut().enumerate() {
                        *a = unsafe { _mm256_loadu_pd(p.add(4 * i)) };
                    }
                }
                // SAFETY: the runs of a chain and the steps of a run are within their vectors
                // (asserted above).
                for run in unsafe { plan.runs.get_unchecked(chain.runs.0..chain.runs.1) } {
                    for &base in unsafe { k.bases.get_unchecked(run.steps.0..run.steps.1) } {
                        // SAFETY: the block lies within cols (asserted above).
                        let p = unsafe { cols.add(base + s0) };
                        for (j, a) in acc.iter_mut().enumerate() {
                            let x = _mm256_cvtps_pd(unsafe { _mm_loadu_ps(p.add(4 * j)) });
                            *a = _mm256_add_pd(*a, x);
                        }
                    }
                    if run.save != NONE {
                        // SAFETY: save < saved.len() (asserted).
                        let p = unsafe { saved.get_unchecked_mut(run.save) }.as_mut_ptr();
                        for (j, a) in acc.iter().enumerate() {
                            unsafe { _mm256_storeu_pd(p.add(4 * j), *a) };
                        }
                    }
                }
                for (b, a) in best.iter_mut().zip(&acc) {
                    *b = _mm256_min_pd(*a, *b);
                }
            }
            let inf = _mm256_set1_pd(f64::INFINITY);
            let mut any_inf = _mm256_setzero_pd();
            for b in &best {
                any_inf = _mm256_or_pd(any_inf, _mm256_cmp_pd::<_CMP_EQ_OQ>(*b, inf));
            }
            let out = if _mm256_movemask_pd(any_inf) != 0 {
                k.block_exact(s0, saved)
            } else {
                let mut out = [0f64; BLOCK];
                for (j, b) in best.iter().enumerate() {
                    // SAFETY: 4 * j + 4 <= BLOCK.
                    unsafe { _mm256_storeu_pd(out.as_mut_ptr().add(4 * j), *b) };
                }
                out
            };
            store(scores, s0, &out);
        }
    }
}

/// The velocity of the best sum at start s, as [`search_naive`] finds it (the first on ties):
/// the kernels keep only the scores; the velocity is needed only for the reported start, and
/// recomputed for it alone.
fn best_velocity(dd: &Matrix, first: usize, s: usize, offsets: &[Vec<usize>]) -> usize {
    let n = dd.n_ref;
    let sums = offsets.iter().map(|off| {
        off.iter().enumerate().fold(0.0, |acc, (t, &o)| {
            let r = s + o.min(n);
            acc + if r >= n { f64::INFINITY } else { dd.get(r, first + t) as f64 }
        })
    });
    argmin(sums.enumerate()).map_or(0, |(k, _)| k)
}

/// The match of query q from its scores (sums of unshifted terms, see [`Unshifted`]) and their
/// group minima; `velocity(s)` gives the best velocity at start s. Also the best start and its
/// score (`None` when every score is NaN).
fn match_from_scores(
    q: usize,
    scores: &Grouped,
    velocity: impl FnOnce(usize) -> usize,
    offsets: &[Vec<usize>],
    n: usize,
    params: &SearchParams,
) -> (RawMatch, Option<(usize, f64)>) {
    let none = RawMatch { query_index: q, reference_index: None, sums: None };
    let Some((s, min)) = scores.best() else {
        return (none, None);
    };
    let lo = s.saturating_sub(params.exclusion_radius);
    let hi = (s + params.exclusion_radius).min(scores.scores.len() - 1);
    let outside = scores.best_outside(lo, hi);
    let ds = offsets[0].len() - 1;
    let reference_index = match params.reported_index {
        ReportedIndex::OpenSeqSlam => Some(s + ds / 2),
        ReportedIndex::TrajectoryCentre => Some(s + offsets[velocity(s)][ds / 2]).filter(|&r| r < n),
    };
    (RawMatch { query_index: q, reference_index, sums: Some((min, outside)) }, Some((s, min)))
}

/// [`match_from_scores`] the plain way, for [`search_naive`].
fn match_from_scores_naive(
    q: usize,
    scores: &[f64],
    best_v: &[usize],
    offsets: &[Vec<usize>],
    n: usize,
    params: &SearchParams,
) -> Match {
    let none = Match { query_index: q, reference_index: None, score: None, accepted: false };
    let Some((s, min)) = argmin(scores.iter().cloned().enumerate()) else {
        return none;
    };
    let lo = s.saturating_sub(params.exclusion_radius);
    let hi = (s + params.exclusion_radius).min(scores.len() - 1);
    let outside = scores.iter().cloned().enumerate().filter(|&(i, _)| i < lo || i > hi);
    let ratio = argmin(outside).map(|(_, min2)| min / min2).filter(|r| !r.is_nan());
    let ds = offsets[0].len() - 1;
    let reference_index = match params.reported_index {
        ReportedIndex::OpenSeqSlam => Some(s + ds / 2),
        ReportedIndex::TrajectoryCentre => Some(s + offsets[best_v[s]][ds / 2]).filter(|&r| r < n),
    };
    Match { query_index: q, reference_index, score: ratio, accepted: ratio.is_some_and(|r| r <= params.threshold) }
}

/// `(score, start)` in the order the candidates are taken: lower score first, the first start on
/// ties (as [`argmin`]; -0.0 and 0.0 are equal).
fn by_score(a: &(f64, usize), b: &(f64, usize)) -> std::cmp::Ordering {
    a.0.partial_cmp(&b.0).expect("finite scores").then(a.1.cmp(&b.1))
}

/// The candidates of one query from its start scores, fast: `best` is the match's start and
/// score, `index(s)` the reference index start s reports (`None`: past the end).
///
/// First only the starts at or under [`pool_bound`] are sorted and taken greedily; if that gives
/// fewer than k (a start reporting no index is suppressed without counting), all finite starts:
/// the k-th candidate is the best start outside the windows of the k - 1 before, which cover at
/// most `(k - 1)(2 radius + 1)` starts, so every candidate is among the `k (2 radius + 1)`
/// lowest `(score, start)` pairs, which are selected (`select_nth_unstable_by`, O(n)) and sorted
/// instead of all n + 1; if that too leaves fewer than k, the whole pool is sorted. Equal to
/// [`candidates_naive`] (tested).
fn candidates_from_scores(
    grouped: &Grouped,
    best: (usize, f64),
    k: usize,
    radius: usize,
    pool: &mut Vec<(f64, usize)>,
    index: impl Fn(usize) -> Option<usize>,
) -> Vec<Candidate> {
    let Some(first) = (k > 0).then(|| index(best.0)).flatten() else {
        return Vec::new();
    };
    let mut out = vec![Candidate { reference_index: first, score: best.1 }];
    if k == 1 || !best.1.is_finite() {
        return out;
    }
    // First the starts at or under the bound of [`pool_bound`], all sorted; if they give fewer
    // than k (starts that report no index were taken without counting), every finite start.
    debug_assert!(grouped.size > 2 * radius);
    let scores = grouped.scores;
    if let Some(bound) = pool_bound(grouped.minima, k) {
        // Only a group whose minimum is at most the bound holds a start at or under it.
        pool.clear();
        for (g, _) in grouped.minima.iter().enumerate().filter(|(_, &low)| low <= bound) {
            let first = g * grouped.size;
            pool.extend(grouped.group(g).iter().enumerate().filter(|(_, &v)| v <= bound).map(|(i, &v)| (v, first + i)));
        }
        pool.sort_unstable_by(by_score);
        take_candidates(pool, best.0, k, radius, &index, &mut out);
        if out.len() == k {
            return out;
        }
    }
    pool.clear();
    pool.extend(scores.iter().enumerate().filter(|(_, v)| v.is_finite()).map(|(i, &v)| (v, i)));
    let mut take = k.saturating_mul(2 * radius + 1).min(pool.len());
    loop {
        if take < pool.len() {
            pool.select_nth_unstable_by(take, by_score);
        }
        pool[..take].sort_unstable_by(by_score);
        take_candidates(&pool[..take], best.0, k, radius, &index, &mut out);
        if out.len() == k || take == pool.len() {
            return out;
        }
        take = pool.len();
    }
}

/// The candidates after the first (`out[0]`, at start `best`) from `sorted` (`(score, start)`
/// pairs in [`by_score`] order): each start not within `radius` of one taken before, until `out`
/// holds k.
fn take_candidates(
    sorted: &[(f64, usize)],
    best: usize,
    k: usize,
    radius: usize,
    index: &impl Fn(usize) -> Option<usize>,
    out: &mut Vec<Candidate>,
) {
    let mut taken = vec![best];
    out.truncate(1);
    for &(v, s) in sorted {
        if out.len() == k {
            break;
        }
        if taken.iter().any(|&t| t.abs_diff(s) <= radius) {
            continue;
        }
        taken.push(s);
        if let Some(r) = index(s) {
            out.push(Candidate { reference_index: r, score: v });
        }
    }
}

/// A bound the scores of the first k candidates do not exceed when every start taken reports an
/// index, so that only the starts at or under it need sorting. Whatever the bound, the starts
/// under it are a prefix of all finite starts in [`by_score`] order, so the greedy pass over them
/// gives a prefix of the candidates; [`candidates_from_scores`] keeps it only when it holds k.
/// Why it suffices: the starts are cut into the blocks of [`Grouped`], each of at least
/// `2 radius + 1` starts (`minima` are their minima). A taken start suppresses `2 radius + 1`
/// starts, which meet at most two blocks; so when the k-th candidate is taken, at most
/// `2 (k - 1)` blocks have been touched, one of the `2 k - 1` blocks of lowest minimum is whole,
/// and its minimum, at most the (2k - 1)-th lowest block minimum, is still open: the k-th
/// candidate (and each before it) scores at most that. `None` when fewer blocks have a finite
/// score.
fn pool_bound(minima: &[f64], k: usize) -> Option<f64> {
    let need = (2 * k).checked_sub(1)?;
    let mut minima: Vec<f64> = minima.iter().copied().filter(|&low| low < f64::INFINITY).collect();
    if minima.len() < need {
        return None;
    }
    let (_, bound, _) = minima.select_nth_unstable_by(need - 1, |a, b| a.total_cmp(b));
    Some(*bound)
}

/// The naive twin of [`candidates_from_scores`], for [`search_naive`]: the literal loop of the
/// definition, one suppressed window and one [`argmin`] over all starts at a time.
fn candidates_naive(scores: &[f64], k: usize, radius: usize, index: impl Fn(usize) -> Option<usize>) -> Vec<Candidate> {
    let mut suppressed = vec![false; scores.len()];
    let mut out = Vec::new();
    let mut only_finite = false;
    while out.len() < k {
        let open =
            scores.iter().cloned().enumerate().filter(|&(i, v)| !suppressed[i] && (!only_finite || v.is_finite()));
        let Some((s, v)) = argmin(open) else { break };
        let r = index(s);
        if out.is_empty() && r.is_none() {
            break;
        }
        for x in &mut suppressed[s.saturating_sub(radius)..=(s + radius).min(scores.len() - 1)] {
            *x = true;
        }
        if let Some(r) = r {
            out.push(Candidate { reference_index: r, score: v });
        }
        if !v.is_finite() {
            break;
        }
        only_finite = true;
    }
    out
}

/// The reference index start s reports (`search.reported_index`), `velocity(s)` its best velocity.
fn reported(
    s: usize,
    velocity: impl Fn(usize) -> usize,
    offsets: &[Vec<usize>],
    n: usize,
    p: &SearchParams,
) -> Option<usize> {
    let ds = offsets[0].len() - 1;
    match p.reported_index {
        ReportedIndex::OpenSeqSlam => Some(s + ds / 2),
        ReportedIndex::TrajectoryCentre => Some(s + offsets[velocity(s)][ds / 2]).filter(|&r| r < n),
    }
}

/// The query frames that have a full sequence around them.
fn searchable(m: usize, ds: usize) -> std::ops::Range<usize> {
    let h = ds / 2;
    if m < ds + 1 {
        0..0
    } else {
        h..m - h
    }
}

/// Matches of every query frame, in parallel over queries with per-thread buffers (no allocation
/// per query), with the fastest kernel of this CPU; the result does not depend on the number
/// of threads.
pub fn search(dd: &Matrix, params: &SearchParams) -> Vec<Match> {
    search_full(dd, params).matches
}

/// [`search`] with the best sequence candidates of every query (`params.candidates` of them at
/// most; see the module documentation): what a run writes.
pub fn search_full(dd: &Matrix, params: &SearchParams) -> Searched {
    search_raw(dd, params).shifted(0.0, params)
}

/// [`search_full`] on z-scores before the global shift, which [`Unshifted::shifted`] applies.
pub fn search_raw(dd: &Matrix, params: &SearchParams) -> Unshifted {
    search_columns_raw(SearchKernel::detect(), dd, 0, dd.n_query, 0..dd.n_query, params)
}

/// [`search`] with the given kernel. Panics if the kernel is not available on this CPU.
pub fn search_with(kernel: SearchKernel, dd: &Matrix, params: &SearchParams) -> Vec<Match> {
    search_columns_full(kernel, dd, 0, dd.n_query, 0..dd.n_query, params).matches
}

/// The search before the global shift ([`Unshifted`]) of the queries `queries` of a matrix of
/// `m` query columns of which `dd` holds the columns `col0 .. col0 + dd.n_query` (the streaming
/// mode's window); `dd` must hold every column the searchable ones among `queries` read (`q -
/// ds/2 ..= q + ds/2`). Exactly what [`search_raw`] gives for those queries on the whole matrix.
pub fn search_columns(
    dd: &Matrix,
    col0: usize,
    m: usize,
    queries: std::ops::Range<usize>,
    params: &SearchParams,
) -> Unshifted {
    search_columns_raw(SearchKernel::detect(), dd, col0, m, queries, params)
}

/// [`search_columns`] with the given kernel, the matches only. Panics if the kernel is not
/// available on this CPU.
pub fn search_columns_with(
    kernel: SearchKernel,
    dd: &Matrix,
    col0: usize,
    m: usize,
    queries: std::ops::Range<usize>,
    params: &SearchParams,
) -> Vec<Match> {
    search_columns_full(kernel, dd, col0, m, queries, params).matches
}

/// [`search_columns`] with the given kernel: matches and candidates. Panics if the kernel is not
/// available on this CPU.
pub fn search_columns_full(
    kernel: SearchKernel,
    dd: &Matrix,
    col0: usize,
    m: usize,
    queries: std::ops::Range<usize>,
    params: &SearchParams,
) -> Searched {
    search_columns_raw(kernel, dd, col0, m, queries, params).shifted(0.0, params)
}

/// [`search_columns_full`] before the global shift ([`Unshifted`]): what the streaming mode
/// and the shards of a run compute. Panics if the kernel is not available on this CPU.
pub fn search_columns_raw(
    kernel: SearchKernel,
    dd: &Matrix,
    col0: usize,
    m: usize,
    queries: std::ops::Range<usize>,
    params: &SearchParams,
) -> Unshifted {
    assert!(kernel.supported(), "{} is not available on this CPU", kernel.name());
    let offsets = trajectory_offsets(params);
    let ds = effective_ds(params.ds);
    let n = dd.n_ref;
    let range = searchable(m, ds);
    let plan = Plan::new(&offsets, ds, n);
    let size = group_size(params.exclusion_radius);
    let (matches, candidates) = queries
        .into_par_iter()
        .map_init(
            || (Scratch::default(), Vec::new(), Vec::new()),
            |(b, pool, minima), q| {
                if !range.contains(&q) || n == 0 {
                    return (RawMatch { query_index: q, reference_index: None, sums: None }, Vec::new());
                }
                start_scores(kernel, dd, col0, q, &plan, b);
                let first = q - ds / 2 - col0;
                let velocity = |s| best_velocity(dd, first, s, &offsets);
                group_minima(&b.scores, size, minima);
                let grouped = Grouped { scores: &b.scores, size, minima };
                let (m, best) = match_from_scores(q, &grouped, velocity, &offsets, n, params);
                let candidates = best.map_or_else(Vec::new, |best| {
                    let index = |s| reported(s, velocity, &offsets, n, params);
                    candidates_from_scores(&grouped, best, params.candidates, params.exclusion_radius, pool, index)
                });
                (m, candidates)
            },
        )
        .unzip();
    Unshifted { matches, candidates }
}

/// The naive twin of [`search`]: builds OpenSeqSLAM's `[DD; inf]` explicitly and evaluates
/// every trajectory literally, one query at a time.
pub fn search_naive(dd: &Matrix, params: &SearchParams) -> Vec<Match> {
    search_naive_full(dd, params).matches
}

/// The naive twin of [`search_full`]: [`search_naive`]'s matches, and the candidates by the
/// literal loop of their definition.
pub fn search_naive_full(dd: &Matrix, params: &SearchParams) -> Searched {
    let ds = effective_ds(params.ds);
    let n = dd.n_ref;
    let vs = velocities(params);
    let offsets = trajectory_offsets(params);
    let padded = |r: usize, q: usize| if r >= n { f64::INFINITY } else { dd.get(r, q) as f64 };
    (0..dd.n_query)
        .map(|q| {
            if !searchable(dd.n_query, ds).contains(&q) || n == 0 {
                return (Match { query_index: q, reference_index: None, score: None, accepted: false }, Vec::new());
            }
            let mut scores = vec![f64::NAN; n + 1];
            let mut best_v = vec![0; n + 1];
            for s in 0..=n {
                let sums: Vec<f64> = vs
                    .iter()
                    .map(|&v| {
                        // From 0.0 as the fast search: `Sum` for f64 starts from -0.0, which gives
                        // -0.0 instead of 0.0 when every term is -0.0.
                        (0..=ds).fold(0.0, |acc, t| {
                            acc + padded((s + (t as f64 * v).floor() as usize).min(n), q - ds / 2 + t)
                        })
                    })
                    .collect();
                if let Some((k, v)) = argmin(sums.into_iter().enumerate()) {
                    scores[s] = v;
                    best_v[s] = k;
                }
            }
            let m = match_from_scores_naive(q, &scores, &best_v, &offsets, n, params);
            let index = |s: usize| reported(s, |s| best_v[s], &offsets, n, params);
            (m, candidates_naive(&scores, params.candidates, params.exclusion_radius, index))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::{Params, Preset};

    #[test]
    fn velocity_sets_of_the_spec() {
        let mut p = Params::preset(Preset::Openseqslam).search;
        let v = velocities(&p);
        assert_eq!(v.len(), 5);
        for (a, b) in v.iter().zip([0.8, 0.9, 1.0, 1.1, 1.2]) {
            assert!((a - b).abs() < 1e-12);
        }
        p.ds = 15; // -> 16: 12.8 : 19.2 -> 7 values, 1.2 never reached
        let v = velocities(&p);
        let want = [0.8, 0.8625, 0.925, 0.9875, 1.05, 1.1125, 1.175];
        assert_eq!(v.len(), want.len());
        for (a, b) in v.iter().zip(want) {
            assert!((a - b).abs() < 1e-12);
        }
        assert_eq!(effective_ds(15), 16);
        assert_eq!(
            trajectory_offsets(&Params::preset(Preset::Openseqslam).search)[0],
            vec![0, 0, 1, 2, 3, 4, 4, 5, 6, 7, 8]
        );
    }

    fn diagonal(n: usize) -> Matrix {
        let mut m = Matrix::zeros(n, n);
        for q in 0..n {
            for r in 0..n {
                m.data[q * n + r] = ((r as f32 - q as f32).abs()).min(20.0) + ((r * 7 + q * 3) % 5) as f32 * 0.01;
            }
        }
        m
    }

    #[test]
    fn fast_equals_naive_and_diagonal_is_found() {
        let dd = diagonal(60);
        for preset in [Preset::Openseqslam, Preset::Paper] {
            let p = Params::preset(preset).search;
            let fast = search(&dd, &p);
            assert_eq!(fast, search_naive(&dd, &p));
            let h = effective_ds(p.ds) / 2;
            for m in &fast[h..60 - h] {
                // At speed 1 both readings of the index agree: OpenSeqSLAM's start + ds/2 (the
                // diagonal start is q - ds/2) and the trajectory's reference at the query
                // (`faster_than_the_reference` tells them apart).
                assert_eq!(m.reference_index, Some(m.query_index), "{preset:?}");
                if m.query_index + h < 60 - p.exclusion_radius {
                    assert!(m.accepted, "{m:?}");
                }
            }
            assert!(fast[..h].iter().all(|m| m.reference_index.is_none() && !m.accepted));
        }
    }

    /// A query driven 1.5 times as fast as the reference: reference r(q) = 1.5 q. OpenSeqSLAM
    /// reports start + ds/2, as if the speed were 1 (1.5 (q - ds/2) + ds/2 = 1.5 q - 5 for ds 20);
    /// the trajectory centre is the reference the best trajectory passes at query q (1.5 q).
    #[test]
    fn faster_than_the_reference() {
        let (n_ref, n_query) = (150, 80);
        let mut data = vec![0f32; n_ref * n_query];
        for q in 0..n_query {
            for r in 0..n_ref {
                data[q * n_ref + r] =
                    ((r as f32 - 1.5 * q as f32).abs()).min(20.0) + ((r * 7 + q * 3) % 5) as f32 * 0.01;
            }
        }
        let dd = Matrix { n_ref, n_query, data };
        let base = SearchParams { ds: 20, vmin: 1.0, vmax: 1.5, ..Params::preset(Preset::Openseqslam).search };
        for (reading, shift) in [(ReportedIndex::OpenSeqSlam, 5.0), (ReportedIndex::TrajectoryCentre, 0.0)] {
            let p = SearchParams { reported_index: reading, ..base };
            let found = search(&dd, &p);
            assert_eq!(found, search_naive(&dd, &p));
            for m in &found[10..60] {
                let want = 1.5 * m.query_index as f64 - shift;
                let r = m.reference_index.unwrap() as f64;
                assert!((r - want).abs() <= 1.0, "{reading:?}: query {} -> {r}, expected about {want}", m.query_index);
            }
        }
    }

    #[test]
    fn nan_sums_are_ignored_and_too_short_gives_none() {
        let mut dd = diagonal(40);
        for q in 0..40 {
            dd.data[q * 40 + 3] = f32::NAN;
        }
        let p = Params::preset(Preset::Openseqslam).search;
        assert_eq!(search(&dd, &p), search_naive(&dd, &p));
        let short = diagonal(8);
        assert!(search(&short, &p).iter().all(|m| m.reference_index.is_none()));
    }

    /// Candidates worked by hand. ds 2, one velocity (1): score(s) = D(s, 0) + D(s + 1, 1) +
    /// D(s + 2, 2). Columns 0 and 2 are zero and column 1 is g, so score(s) = g[s + 1] for
    /// s <= 9 and inf for s = 10, 11, 12 (their trajectories reach the row of inf).
    #[test]
    fn candidates_by_hand() {
        let g = [9.0, 3.0, 8.0, 2.0, 2.5, 7.0, 1.0, 6.0, 4.0, 4.0, 9.0, 9.0];
        let mut dd = Matrix::zeros(12, 3);
        dd.data[12..24].copy_from_slice(&g);
        let p = SearchParams {
            ds: 2,
            vmin: 1.0,
            vmax: 1.0,
            exclusion_radius: 1,
            candidates: 10,
            ..Params::preset(Preset::Openseqslam).search
        };
        // Scores of starts 0..=9: 3 8 2 2.5 7 1 6 4 4 9. Best: start 5 (1), suppressing 4..=6;
        // then start 2 (2; start 3's 2.5 is inside its window: not a distinct place), suppressing
        // 1..=3; then start 0 (3); then the tie of starts 7 and 8 (4): the first, 7, which
        // suppresses 8; then 9 (9). Left: only the infinite starts, which are not candidates.
        // Reported index (OpenSeqSLAM): start + ds/2 = start + 1.
        let want = [(6, 1.0), (3, 2.0), (1, 3.0), (8, 4.0), (10, 9.0)];
        for found in [search_full(&dd, &p), search_naive_full(&dd, &p)] {
            assert_eq!(found.candidates[0], [] as [Candidate; 0]);
            assert_eq!(found.candidates[2], [] as [Candidate; 0]);
            let got: Vec<_> = found.candidates[1].iter().map(|c| (c.reference_index, c.score)).collect();
            assert_eq!(got, want);
            // Candidate 0 is the match; its ratio is 1 over the best outside 4..=6 (2).
            assert_eq!(found.matches[1].reference_index, Some(6));
            assert_eq!(found.matches[1].score, Some(0.5));
        }
        for k in [0, 1, 3] {
            let p = SearchParams { candidates: k, ..p };
            let got: Vec<_> = search_full(&dd, &p).candidates[1].iter().map(|c| c.reference_index).collect();
            assert_eq!(got, want[..k].iter().map(|w| w.0).collect::<Vec<_>>(), "K = {k}");
        }
        // Radius 0: every start its own place, in score order (2.5 now a candidate).
        let p0 = SearchParams { exclusion_radius: 0, candidates: 4, ..p };
        let got: Vec<_> = search_full(&dd, &p0).candidates[1].iter().map(|c| c.reference_index).collect();
        assert_eq!(got, [6, 3, 4, 1]);
        // The trajectory-centre reading reports start + floor(1 * 1) = start + 1 too.
        let pc = SearchParams { reported_index: ReportedIndex::TrajectoryCentre, ..p };
        assert_eq!(search_full(&dd, &pc).candidates[1].len(), want.len());
    }

    /// [`candidates_from_scores`] (the pool bounded by [`pool_bound`], or whole where it gives no
    /// bound) against [`candidates_naive`] on the [`score_cases`] that stress the bound.
    #[test]
    fn bounded_pool_candidates_equal_naive() {
        let index = |s: usize| (s % 11 != 3).then_some(s + 1);
        let mut pool = Vec::new();
        for (c, scores) in score_cases().iter().enumerate() {
            for (k, radius) in [(1, 0), (2, 0), (5, 0), (3, 2), (8, 5), (20, 10), (50, 10), (200, 3), (20, 40)] {
                let want = candidates_naive(scores, k, radius, index);
                let mut minima = Vec::new();
                group_minima(scores, group_size(radius), &mut minima);
                let grouped = Grouped { scores, size: group_size(radius), minima: &minima };
                let best = grouped.best();
                assert_eq!(best.map(|(s, v)| (s, v.to_bits())), first_argmin(&[scores]).map(|(s, v)| (s, v.to_bits())));
                let got = match best {
                    Some(b) => candidates_from_scores(&grouped, b, k, radius, &mut pool, index),
                    None => Vec::new(),
                };
                assert_eq!(got, want, "case {c}, k {k}, radius {radius}");
            }
        }
    }

    /// [`Grouped::best`] and [`Grouped::best_outside`] give [`first_argmin`]'s start and bits
    /// (the sign of a zero included) for every window of every radius, on [`score_cases`] and on
    /// scores short of one group or of every lane.
    #[test]
    fn group_minima_give_first_argmin() {
        let mut cases = score_cases();
        cases.push(vec![3.0, -0.0, 0.0, 2.0, -0.0]);
        cases.push(vec![f64::NAN, f64::INFINITY, 5.0]);
        cases.push(vec![f64::NAN; 9]);
        cases.push(vec![f64::INFINITY, f64::NAN, f64::INFINITY]);
        cases.push((0..40).map(|i| if i % 2 == 0 { 0.0 } else { -0.0 }).collect());
        let bits = |v: Option<f64>| v.map(f64::to_bits);
        for (c, scores) in cases.iter().enumerate() {
            for radius in [0, 1, 2, 5, 10, 40] {
                let mut minima = Vec::new();
                group_minima(scores, group_size(radius), &mut minima);
                let grouped = Grouped { scores, size: group_size(radius), minima: &minima };
                let want = first_argmin(&[scores]);
                assert_eq!(grouped.best().map(|(s, v)| (s, v.to_bits())), want.map(|(s, v)| (s, v.to_bits())));
                for s in (0..scores.len()).step_by(3).chain([scores.len() - 1]) {
                    let (lo, hi) = (s.saturating_sub(radius), (s + radius).min(scores.len() - 1));
                    let want = first_argmin(&[&scores[..lo], &scores[hi + 1..]]).map(|(_, v)| v);
                    assert_eq!(bits(grouped.best_outside(lo, hi)), bits(want), "case {c}, radius {radius}, start {s}");
                }
            }
        }
    }

    /// Scores that stress the search's passes over them: ties everywhere, monotone runs (the best
    /// starts all in one block), blocks without a finite score, NaN, inf and zeros of both signs.
    fn score_cases() -> Vec<Vec<f64>> {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let n = 997;
        let mut cases: Vec<Vec<f64>> = vec![
            (0..n).map(|i| i as f64).collect(),
            (0..n).map(|i| (n - i) as f64).collect(),
            vec![1.0; n],
            (0..n).map(|i| (i % 7) as f64).collect(),
            (0..n).map(|i| if i < 600 { f64::NAN } else { i as f64 }).collect(),
            (0..n).map(|i| if i % 50 < 45 { f64::INFINITY } else { (i % 13) as f64 }).collect(),
            (0..n).map(|i| if i % 3 == 0 { -0.0 } else { (i % 2) as f64 }).collect(),
            (0..n).map(|i| [0.0, -0.0, -2.5, 1.0, -2.5][i * 7 % 5]).collect(),
        ];
        for _ in 0..20 {
            cases.push(
                (0..n)
                    .map(|_| match next() % 20 {
                        0 => f64::NAN,
                        1 => f64::INFINITY,
                        v => (v % 9) as f64 + (next() % 1000) as f64 * 1e-3,
                    })
                    .collect(),
            );
        }
        cases
    }
}
