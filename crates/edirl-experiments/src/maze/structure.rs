//! Maze ids and the structured environment set: per-cell choices of which neighbours block, for extended VI.

use super::*;

/// The id of a maze relative to the base layout.
pub fn maze_id(base: &MazeLayout, maze: &MazeLayout) -> EnvId {
    let obs = maze.obstacles();
    if obs == base.obstacles() {
        EnvId("base".into())
    } else {
        EnvId(format!("obstacles={}", obs.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(",")))
    }
}

/// The maze of an id, checking that every obstacle sits on a cell where obstacles may go.
pub fn parse_maze_id(base: &MazeLayout, id: &EnvId) -> Result<MazeLayout, String> {
    if id.0 == "base" {
        return Ok(base.clone());
    }
    let list =
        id.0.strip_prefix("obstacles=")
            .ok_or_else(|| format!("unknown maze id `{id}` (expected `base` or `obstacles=...`)"))?;
    let allowed: BTreeSet<usize> = base.free_cells().into_iter().chain(base.obstacles()).collect();
    let mut cells = Vec::new();
    for part in list.split(',').filter(|p| !p.is_empty()) {
        let s: usize = part.parse().map_err(|_| format!("maze id `{id}`: `{part}` is not a state"))?;
        if !allowed.contains(&s) {
            return Err(format!("maze id `{id}`: state {s} cannot hold an obstacle"));
        }
        cells.push(s);
    }
    let cleared = base.without_obstacles(&base.obstacles());
    Ok(cleared.with_obstacles(&cells))
}

/// Cells whose obstacle state design may change: free non-start cells and existing obstacles.
pub(super) fn blockable(base: &MazeLayout) -> BTreeSet<usize> {
    base.free_cells().into_iter().chain(base.obstacles()).collect()
}

/// The neighbour of `s` in direction `d`, if on the grid.
pub(super) fn neighbour(m: &MazeLayout, s: usize, d: usize) -> Option<usize> {
    let (x, y) = m.coords(s);
    let mv = edirl_envs::maze::ACTIONS[d];
    let (nx, ny) = (x as i64 + mv.dx as i64, y as i64 + mv.dy as i64);
    (nx >= 0 && ny >= 0 && nx < m.width as i64 && ny < m.height as i64).then(|| ny as usize * m.width + nx as usize)
}

const DIRS: [usize; 4] = [NORTH, EAST, SOUTH, WEST];

/// One state's rows when the neighbours in `blocked` block (and walls always do), with slip.
pub(super) fn rows_with_blocked(
    m: &MazeLayout,
    s: usize,
    blocked: &BTreeSet<usize>,
    slip: f64,
) -> Vec<Vec<(usize, f64)>> {
    let dest = |d: usize| -> usize {
        if d == edirl_envs::maze::STAY {
            return s;
        }
        match neighbour(m, s, d) {
            Some(n) if !m.cells[n].blocks() && !blocked.contains(&n) => n,
            _ => s,
        }
    };
    (0..N_ACTIONS)
        .map(|a| {
            let mut row = vec![(dest(a), 1.0 - slip)];
            if slip > 0.0 {
                for d in DIRS {
                    row.push((dest(d), slip / 4.0));
                }
            }
            row.retain(|e| e.1 > 0.0);
            row
        })
        .collect()
}

/// The structured relaxation of the maze set (see the module docs), with, for every state and choice, the
/// neighbours it blocks (`None` for "this cell is an obstacle").
pub struct MazeStructure {
    pub set: StructuredSet,
    pub meaning: Vec<Vec<Option<Vec<usize>>>>,
}

/// Build the structured relaxation of the maze set around `base` (obstacles cleared: choices re-add them).
pub fn maze_structure(base: &MazeLayout, slip: f64) -> MazeStructure {
    let free = base.without_obstacles(&base.obstacles());
    let can_block = blockable(base);
    let ns = free.n_states();
    let mut choices = Vec::with_capacity(ns);
    let mut meaning = Vec::with_capacity(ns);
    for s in 0..ns {
        if free.cells[s].blocks() {
            choices.push(vec![StateChoice { label: Some("wall".into()), rows: vec![vec![(s, 1.0)]; N_ACTIONS] }]);
            meaning.push(vec![None]);
            continue;
        }
        let nbrs: Vec<usize> =
            DIRS.iter().filter_map(|&d| neighbour(&free, s, d)).filter(|n| can_block.contains(n)).collect();
        let mut cs = Vec::new();
        let mut ms = Vec::new();
        for mask in 0u32..(1 << nbrs.len()) {
            let blocked: BTreeSet<usize> =
                nbrs.iter().enumerate().filter(|(i, _)| mask & (1 << i) != 0).map(|(_, &n)| n).collect();
            cs.push(StateChoice { label: None, rows: rows_with_blocked(&free, s, &blocked, slip) });
            ms.push(Some(blocked.into_iter().collect()));
        }
        if can_block.contains(&s) {
            cs.push(StateChoice { label: Some("obstacle".into()), rows: vec![vec![(s, 1.0)]; N_ACTIONS] });
            ms.push(None);
        }
        choices.push(cs);
        meaning.push(ms);
    }
    let set = StructuredSet::new(ns, N_ACTIONS, choices).expect("maze rows are valid distributions");
    MazeStructure { set, meaning }
}

impl MazeStructure {
    /// Consistent mazes read off a choice vector: obstacles where cells chose to be obstacles; where any
    /// neighbour treats a cell as blocked; where most of its neighbours do.
    pub fn to_mazes(&self, base: &MazeLayout, choice: &[usize]) -> Vec<MazeLayout> {
        let free = base.without_obstacles(&base.obstacles());
        let can_block = blockable(base);
        let mut own = BTreeSet::new();
        let mut votes_for = vec![0usize; free.n_states()];
        let mut votes_against = vec![0usize; free.n_states()];
        for (s, &c) in choice.iter().enumerate() {
            match &self.meaning[s][c] {
                None if can_block.contains(&s) => {
                    own.insert(s);
                }
                None => {}
                Some(blocked) => {
                    for d in DIRS {
                        if let Some(n) = neighbour(&free, s, d).filter(|n| can_block.contains(n)) {
                            if blocked.contains(&n) {
                                votes_for[n] += 1;
                            } else {
                                votes_against[n] += 1;
                            }
                        }
                    }
                }
            }
        }
        let any: BTreeSet<usize> =
            own.iter().copied().chain((0..votes_for.len()).filter(|&n| votes_for[n] > 0)).collect();
        let most: BTreeSet<usize> =
            own.iter().copied().chain((0..votes_for.len()).filter(|&n| votes_for[n] > votes_against[n])).collect();
        let mut out: Vec<MazeLayout> = Vec::new();
        for cells in [own, any, most] {
            let v: Vec<usize> = cells.into_iter().collect();
            let m = free.with_obstacles(&v);
            if !out.contains(&m) {
                out.push(m);
            }
        }
        out
    }
}
