//! Exact order statistics of a column too long to hold: passes over the
//! values that narrow each wanted rank's bracket by histograms of the
//! values' order keys, then one pass that collects only the values inside
//! the brackets. The answer is the value a full sort would put at that
//! rank (total order, as `f64::total_cmp`), bit for bit.

/// Bits of the order key a histogram pass resolves: 65 536 bins.
const BIN_BITS: u32 = 16;

/// An order-preserving key: `a.total_cmp(&b)` is `key(a).cmp(&key(b))`.
pub(crate) fn key(x: f64) -> u64 {
    let bits = x.to_bits();
    if bits >> 63 == 1 {
        !bits
    } else {
        bits | (1 << 63)
    }
}

pub(crate) fn from_key(k: u64) -> f64 {
    f64::from_bits(if k >> 63 == 1 { k & !(1 << 63) } else { !k })
}

/// One wanted rank of one column: the keys `lo .. lo + 2^bits` hold it, as
/// the `rank`-th (from 0) of the `count` values there.
#[derive(Clone, Debug)]
struct Bracket {
    column: usize,
    lo: u64,
    bits: u32,
    rank: u64,
    count: u64,
    value: Option<f64>,
}

impl Bracket {
    fn holds(&self, k: u64) -> bool {
        self.bits == 64 || (k >= self.lo && (k - self.lo) >> self.bits == 0)
    }

    /// The histogram step of this pass: bins of `2^shift` keys.
    fn shift(&self) -> u32 {
        self.bits - BIN_BITS.min(self.bits)
    }
}

/// A pass over every value of the columns, in any order, the same values
/// each time: it calls its argument once per row with the row's value in
/// each column. An error ends the search.
pub type Pass<'a, const K: usize> = &'a mut dyn FnMut(&mut dyn FnMut([f64; K])) -> Result<(), String>;

/// The values at ascending-order ranks `ranks[c]` (from 0) of column `c` of
/// the `n` rows `pass` visits, exact, holding at most about `budget`
/// values at a time, all wanted ranks together (and one 65 536-bin
/// histogram per wanted rank): narrowing passes (16 key bits each, at
/// most four per rank) and one collecting pass.
pub fn order_statistics<const K: usize>(
    n: u64,
    ranks: &[Vec<u64>; K],
    budget: usize,
    pass: Pass<'_, K>,
) -> Result<[Vec<f64>; K], String> {
    let mut brackets = narrowed(n, ranks, budget, pass)?;
    collect(&mut brackets, pass)?;
    let mut out: [Vec<f64>; K] = std::array::from_fn(|_| Vec::new());
    for b in brackets {
        out[b.column].push(b.value.expect("every bracket is resolved"));
    }
    Ok(out)
}

/// The brackets of the wanted ranks, narrowed by histogram passes until
/// the values inside the unresolved ones number at most `budget` in all:
/// each unresolved bracket holds at most its share, `budget` divided by
/// their number.
fn narrowed<const K: usize>(
    n: u64,
    ranks: &[Vec<u64>; K],
    budget: usize,
    pass: Pass<'_, K>,
) -> Result<Vec<Bracket>, String> {
    let mut brackets: Vec<Bracket> = ranks
        .iter()
        .enumerate()
        .flat_map(|(column, rs)| {
            rs.iter().map(move |&rank| Bracket {
                column,
                lo: 0,
                bits: 64,
                rank,
                count: n,
                value: None,
            })
        })
        .collect();
    if let Some(b) = brackets.iter().find(|b| b.rank >= n) {
        return Err(format!("rank {} of {n} values", b.rank));
    }
    loop {
        let open = brackets.iter().filter(|b| b.value.is_none()).count();
        let share = (budget / open.max(1)) as u64;
        let narrowing: Vec<usize> = (0..brackets.len())
            .filter(|&i| brackets[i].value.is_none() && brackets[i].count > share)
            .collect();
        if narrowing.is_empty() {
            return Ok(brackets);
        }
        narrow(&mut brackets, &narrowing, pass)?;
    }
}

/// One histogram pass: each bracket in `which` shrinks to the bin that holds its rank.
fn narrow<const K: usize>(brackets: &mut [Bracket], which: &[usize], pass: Pass<'_, K>) -> Result<(), String> {
    let mut histograms: Vec<Vec<u64>> = which
        .iter()
        .map(|&i| vec![0; 1 << (brackets[i].bits - brackets[i].shift())])
        .collect();
    {
        let active: Vec<&Bracket> = which.iter().map(|&i| &brackets[i]).collect();
        pass(&mut |row| {
            for (b, h) in active.iter().zip(histograms.iter_mut()) {
                let k = key(row[b.column]);
                if b.holds(k) {
                    h[((k - b.lo) >> b.shift()) as usize] += 1;
                }
            }
        })?;
    }
    for (&i, h) in which.iter().zip(&histograms) {
        let b = &mut brackets[i];
        let total: u64 = h.iter().sum();
        if total != b.count {
            return Err(format!(
                "a pass saw {total} values where the previous one saw {}: the values changed between passes",
                b.count
            ));
        }
        let shift = b.shift();
        let mut below = 0;
        for (bin, &c) in h.iter().enumerate() {
            if b.rank < below + c {
                b.lo += (bin as u64) << shift;
                b.bits = shift;
                b.rank -= below;
                b.count = c;
                break;
            }
            below += c;
        }
        if b.bits == 0 {
            b.value = Some(from_key(b.lo));
        }
    }
    Ok(())
}

/// The collecting pass: the values inside each unresolved bracket, sorted.
fn collect<const K: usize>(brackets: &mut [Bracket], pass: Pass<'_, K>) -> Result<(), String> {
    let open: Vec<usize> = (0..brackets.len()).filter(|&i| brackets[i].value.is_none()).collect();
    if open.is_empty() {
        return Ok(());
    }
    let mut held: Vec<Vec<f64>> = open
        .iter()
        .map(|&i| Vec::with_capacity(brackets[i].count as usize))
        .collect();
    {
        let active: Vec<&Bracket> = open.iter().map(|&i| &brackets[i]).collect();
        pass(&mut |row| {
            for (b, values) in active.iter().zip(held.iter_mut()) {
                let x = row[b.column];
                if b.holds(key(x)) {
                    values.push(x);
                }
            }
        })?;
    }
    for (&i, mut values) in open.iter().zip(held) {
        let b = &mut brackets[i];
        if values.len() as u64 != b.count {
            return Err(format!(
                "a pass saw {} values where the previous one saw {}: the values changed between passes",
                values.len(),
                b.count
            ));
        }
        values.sort_by(f64::total_cmp);
        b.value = Some(values[b.rank as usize]);
    }
    Ok(())
}

/// The values at `ranks` (from 0, in any order, repeats allowed) of
/// `values` in `f64::total_cmp` order, in the order of `ranks`: what a full
/// sort would put there, found by successive selections (linear time);
/// `values` is left reordered.
pub(crate) fn select_ranks(values: &mut [f64], ranks: &[u64]) -> Vec<f64> {
    let mut wanted: Vec<u64> = ranks.to_vec();
    wanted.sort_unstable();
    wanted.dedup();
    let mut found = Vec::with_capacity(wanted.len());
    let mut start = 0usize;
    for &rank in &wanted {
        let rank = rank as usize;
        let (_, value, _) = values[start..].select_nth_unstable_by(rank - start, f64::total_cmp);
        found.push(*value);
        // Everything before `rank` now orders at or below it.
        start = rank;
    }
    ranks
        .iter()
        .map(|r| found[wanted.binary_search(r).unwrap_or_default()])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 20 000 values spread over [1, 2) fall into 16 bins of the first
    /// histogram (the keys' top 16 bits: sign, exponent and 4 mantissa
    /// bits), 1 250 in each: under a budget of 5 000 each of 14 wanted
    /// ranks' brackets fits alone, but together they would hold 17 500. The
    /// brackets left to the collecting pass must hold at most the budget in
    /// all, and the values found must be those of a full sort.
    #[test]
    fn the_collecting_pass_holds_at_most_the_budget_in_all() {
        let values: Vec<f64> = (0..20_000u64)
            .map(|i| 1.0 + ((i * 7_919) % 20_000) as f64 / 20_000.0)
            .collect();
        let wanted: Vec<u64> = (0..14).map(|k| 700 + k * 1_350).collect();
        let ranks = [wanted.clone()];
        let budget = 5_000;
        let mut pass = |visit: &mut dyn FnMut([f64; 1])| {
            values.iter().for_each(|x| visit([*x]));
            Ok(())
        };
        let brackets = narrowed(values.len() as u64, &ranks, budget, &mut pass).expect("narrowed");
        let held: u64 = brackets.iter().filter(|b| b.value.is_none()).map(|b| b.count).sum();
        assert!(held <= budget as u64, "{held} values to collect, budget {budget}");
        let found = order_statistics(values.len() as u64, &ranks, budget, &mut pass).expect("found");
        let mut sorted = values.clone();
        sorted.sort_by(f64::total_cmp);
        let expected: Vec<f64> = wanted.iter().map(|&r| sorted[r as usize]).collect();
        assert_eq!(found[0], expected);
    }

    #[test]
    fn the_order_key_follows_total_order() {
        let xs = [
            f64::NEG_INFINITY,
            -3.5,
            -1e-300,
            -0.0,
            0.0,
            1e-300,
            2.0,
            7.25e10,
            f64::INFINITY,
        ];
        for w in xs.windows(2) {
            assert!(key(w[0]) < key(w[1]), "{} < {}", w[0], w[1]);
        }
        for x in xs {
            assert_eq!(from_key(key(x)).to_bits(), x.to_bits());
        }
    }

    /// Selection gives a full sort's values bit for bit, at ranks in any
    /// order and repeated, on ties, signed zeros and infinities.
    #[test]
    fn selected_ranks_are_those_of_a_full_sort() {
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for n in [1usize, 2, 3, 10, 101, 1000] {
            let values: Vec<f64> = (0..n)
                .map(|_| match next() % 6 {
                    0 => 0.0,
                    1 => -0.0,
                    2 => f64::INFINITY,
                    3 => (next() % 5) as f64,
                    _ => (next() % 1_000_000) as f64 / 7.0 - 70_000.0,
                })
                .collect();
            let mut full = values.clone();
            full.sort_by(f64::total_cmp);
            let ranks: Vec<u64> = [n - 1, 0, n / 2, n / 2, n / 3, n - 1, (n * 9) / 10]
                .iter()
                .map(|&r| r as u64)
                .collect();
            let mut work = values.clone();
            let got = select_ranks(&mut work, &ranks);
            let want: Vec<u64> = ranks.iter().map(|&r| full[r as usize].to_bits()).collect();
            assert_eq!(got.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), want, "n = {n}");
        }
    }
}
