//! A signal's credit over what was on screen: which picks (and, for a
//! person who judges moves, which moves) it may have been about, and by
//! how much; a pick judged once is spoken for ([`credit_picks`]).

/// One credited move a signal may have been about.
#[derive(Debug, Clone, PartialEq)]
pub struct CreditedMove {
    /// Per fruit type: +1 if the move brought the robot nearer the nearest
    /// fruit of that type (by rows and columns), -1 if further, 0 neither
    /// (or none left).
    pub toward: Vec<i8>,
    /// Its credit.
    pub weight: f64,
}

/// One credited pick a signal may have been about.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CreditedPick {
    /// The fruit type picked.
    pub kind: usize,
    /// Its credit (the share of the window its display covered).
    pub weight: f64,
}

/// One signal's credit over the picks in its window. Each item is a pick's
/// type, its window credit and the share of it no earlier signal has
/// taken (1 for a pick no signal has spoken about yet). With `once` (a
/// person judges each pick once) a pick counts by its window credit times
/// that share, else by its window credit alone. Either way this signal
/// then takes its part of each pick: the share left is multiplied by
/// 1 - (the pick's weight / all the picks' weights), so a pick that is the
/// only one in a window is spoken for, and later signals are read as about
/// the others.
pub fn credit_picks<'a>(
    once: bool,
    picks: impl IntoIterator<Item = (usize, f64, &'a mut f64)>,
) -> Vec<CreditedPick> {
    let steps = picks.into_iter().map(|(kind, c, left)| (StepKind::Pick(kind), c, left));
    credit_steps(once, steps).0
}

/// What a credited step was.
#[derive(Debug, Clone, Copy)]
pub enum StepKind<'a> {
    /// A pick of this fruit type.
    Pick(usize),
    /// A move, with what it went toward ([`CreditedMove::toward`]).
    Move(&'a [i8]),
}

/// [`credit_picks`] over picks and moves alike (a person who judges moves
/// judges each step once): the credited picks and the credited moves.
pub fn credit_steps<'a>(
    once: bool,
    steps: impl IntoIterator<Item = (StepKind<'a>, f64, &'a mut f64)>,
) -> (Vec<CreditedPick>, Vec<CreditedMove>) {
    let mut steps: Vec<(StepKind<'a>, f64, &mut f64)> = steps.into_iter().collect();
    let weight = |credit: f64, left: f64| if once { credit * left } else { credit };
    let total: f64 = steps.iter().map(|(_, c, left)| weight(*c, **left)).sum();
    let (mut picks, mut moves) = (Vec::new(), Vec::new());
    for (kind, c, left) in &steps {
        let weight = weight(*c, **left);
        // (A NaN credit is no credit.)
        if weight > 0.0 {
            match kind {
                StepKind::Pick(kind) => picks.push(CreditedPick { kind: *kind, weight }),
                StepKind::Move(toward) => {
                    moves.push(CreditedMove { toward: toward.to_vec(), weight })
                }
            }
        }
    }
    if total > 0.0 {
        for (_, c, left) in &mut steps {
            let share = weight(*c, **left) / total;
            **left *= 1.0 - share;
        }
    }
    (picks, moves)
}

/// Per fruit type, whether a robot that moved `from` to `to` went toward
/// the nearest fruit of that type among `fruits` (by rows and columns, the
/// first on ties): +1 nearer, -1 further, 0 neither or none of that type
/// ([`CreditedMove::toward`]).
pub fn toward_types(
    types: usize,
    fruits: impl IntoIterator<Item = (mirl_env::Cell, usize)>,
    from: mirl_env::Cell,
    to: mirl_env::Cell,
) -> Vec<i8> {
    let distance = |a: mirl_env::Cell, b: mirl_env::Cell| a.0.abs_diff(b.0) + a.1.abs_diff(b.1);
    let mut nearest: Vec<Option<(u32, mirl_env::Cell)>> = vec![None; types];
    for (cell, kind) in fruits {
        let d = distance(from, cell);
        if let Some(slot) = nearest.get_mut(kind)
            && slot.is_none_or(|(best, _)| d < best)
        {
            *slot = Some((d, cell));
        }
    }
    nearest
        .iter()
        .map(|n| match n {
            None => 0,
            Some((before, cell)) => match distance(to, *cell).cmp(before) {
                std::cmp::Ordering::Less => 1,
                std::cmp::Ordering::Greater => -1,
                std::cmp::Ordering::Equal => 0,
            },
        })
        .collect()
}
