//! The discrete maze of the paper (Section 6.1, Figures 1, 2, 6 and 8).
//!
//! A maze is a rectangular grid of [`Cell`]s with a start cell. States are cells, indexed row-major
//! (`y * width + x`, x to the right, y downwards, as in minigrid). The agent has five absolute moves
//! ([`ACTIONS`]: stay, north, east, south, west). Walls (the layout's own) and obstacles (the grey squares that
//! environment design adds, removes or moves) block movement; goal and lava cells do not and are not terminal.
//! The reward is state-only: [`MazeLayout::reward`].
//!
//! Text form, one line per row: `#` wall, `.` free, `o` obstacle, `G` goal, `L` lava, `S` start (a free cell):
//!
//! ```text
//! #########
//! #S......#
//! #..LL.G.#
//! ```
//!
//! JSON form: [`MazeFile`], `{ "grid": ["#########", "#S......#", ...] }`; [`MazeLayout`] itself (de)serialises
//! as that object.

use edirl_envset::{Candidate, CandidateSet, EnvId, EnvSetError};
use edirl_mdp::io::{parse_json, read_text, FileError};
use edirl_mdp::Transitions;
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::collections::{HashSet, VecDeque};
use std::fmt;
use std::path::Path;
use std::str::FromStr;
use std::sync::Arc;

/// What occupies one grid cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Cell {
    /// An empty cell the agent may enter; obstacles may be placed here (unless it is the start).
    Free,
    /// A wall of the layout (the outer ring and any interior walls); blocks movement, never moved by design.
    Wall,
    /// A grey obstacle added by environment design; blocks movement like a wall.
    Obstacle,
    /// A goal cell (reward `goal`, +1 in the paper); passable and not terminal.
    Goal,
    /// A lava cell (reward `lava`); passable and not terminal.
    Lava,
}

impl Cell {
    /// Whether the cell blocks movement (walls and obstacles).
    pub fn blocks(self) -> bool {
        matches!(self, Cell::Wall | Cell::Obstacle)
    }

    /// The character of the text form (`S` is not a cell kind: the start is a free cell).
    pub fn to_char(self) -> char {
        match self {
            Cell::Free => '.',
            Cell::Wall => '#',
            Cell::Obstacle => 'o',
            Cell::Goal => 'G',
            Cell::Lava => 'L',
        }
    }

    /// The cell kind of a text-form character, `None` for unknown characters and for `S`.
    pub fn from_char(c: char) -> Option<Cell> {
        match c {
            '.' => Some(Cell::Free),
            '#' => Some(Cell::Wall),
            'o' => Some(Cell::Obstacle),
            'G' => Some(Cell::Goal),
            'L' => Some(Cell::Lava),
            _ => None,
        }
    }
}

/// One of the five absolute moves: a name and the displacement it attempts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Move {
    /// Lower-case name (`"stay"`, `"north"`, ...), as used in trajectory files and plots.
    pub name: &'static str,
    /// Change of x (to the right).
    pub dx: i32,
    /// Change of y (downwards).
    pub dy: i32,
}

/// Action index of "stay".
pub const STAY: usize = 0;
/// Action index of "north" (y - 1).
pub const NORTH: usize = 1;
/// Action index of "east" (x + 1).
pub const EAST: usize = 2;
/// Action index of "south" (y + 1).
pub const SOUTH: usize = 3;
/// Action index of "west" (x - 1).
pub const WEST: usize = 4;
/// Number of maze actions.
pub const N_ACTIONS: usize = 5;

/// The maze actions in index order: stay, north, east, south, west (absolute, not minigrid's egocentric turns).
pub const ACTIONS: [Move; N_ACTIONS] = [
    Move { name: "stay", dx: 0, dy: 0 },
    Move { name: "north", dx: 0, dy: -1 },
    Move { name: "east", dx: 1, dy: 0 },
    Move { name: "south", dx: 0, dy: 1 },
    Move { name: "west", dx: -1, dy: 0 },
];

/// How many layouts [`MazeLayout::random_nonblocking`] samples before giving up and returning the base.
pub const NONBLOCKING_ATTEMPTS: usize = 100;

/// How many draws [`MazeLayout::candidate_mazes`] spends on one candidate slot before skipping it.
pub const CANDIDATE_ATTEMPTS: usize = 100;

/// Why a maze grid or layout was rejected. Lines and columns are 1-based; for the JSON form, line `n` is the
/// `n`-th string of `grid`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MazeError {
    /// A character that is none of `# . o G L S`.
    #[error("line {line}, column {column}: unknown character {ch:?}")]
    UnknownChar {
        /// 1-based line.
        line: usize,
        /// 1-based column (in characters).
        column: usize,
        /// The offending character.
        ch: char,
    },
    /// A row whose length differs from the first row's.
    #[error("line {line}: {found} cells, but line {first_line} has {expected} (rows must have equal length)")]
    Ragged {
        /// 1-based line of the offending row.
        line: usize,
        /// Its number of cells.
        found: usize,
        /// 1-based line of the first row.
        first_line: usize,
        /// The first row's number of cells.
        expected: usize,
    },
    /// No `S` in the grid.
    #[error("no start cell 'S'")]
    NoStart,
    /// A second `S`.
    #[error("line {line}, column {column}: a second start cell 'S' (the first is at line {first_line}, column {first_column})")]
    TwoStarts {
        /// 1-based line of the second start.
        line: usize,
        /// 1-based column of the second start.
        column: usize,
        /// 1-based line of the first start.
        first_line: usize,
        /// 1-based column of the first start.
        first_column: usize,
    },
    /// No rows, or only blank lines.
    #[error("the grid is empty")]
    Empty,
    /// A layout built in code that is inconsistent (wrong cell count, start out of range or not free).
    #[error("{0}")]
    Invalid(String),
}

/// A maze: grid size, cells (row-major, `y * width + x`) and the start cell `(x, y)`.
///
/// The fields are public for convenience; [`MazeLayout::validate`] checks a layout assembled by hand
/// (the parsers and presets always return valid layouts).
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "MazeFile", into = "MazeFile")]
pub struct MazeLayout {
    /// Number of columns.
    pub width: usize,
    /// Number of rows.
    pub height: usize,
    /// `cells[y * width + x]`.
    pub cells: Vec<Cell>,
    /// The start cell `(x, y)`; it is a [`Cell::Free`] cell.
    pub start: (usize, usize),
}

/// The JSON form of a maze: `{ "grid": ["#########", "#S......#", ...] }`, one string per row in the text form.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MazeFile {
    /// The rows, top (y = 0) first.
    pub grid: Vec<String>,
}

impl TryFrom<MazeFile> for MazeLayout {
    type Error = MazeError;
    fn try_from(f: MazeFile) -> Result<Self, MazeError> {
        MazeLayout::from_grid(&f.grid)
    }
}

impl From<MazeLayout> for MazeFile {
    fn from(m: MazeLayout) -> Self {
        MazeFile::from(&m)
    }
}

impl From<&MazeLayout> for MazeFile {
    fn from(m: &MazeLayout) -> Self {
        MazeFile { grid: m.text_rows() }
    }
}

impl FromStr for MazeLayout {
    type Err = MazeError;
    fn from_str(s: &str) -> Result<Self, MazeError> {
        MazeLayout::parse(s)
    }
}

impl fmt::Display for MazeLayout {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.to_text())
    }
}

impl MazeLayout {
    /// A validated layout.
    pub fn new(width: usize, height: usize, cells: Vec<Cell>, start: (usize, usize)) -> Result<Self, MazeError> {
        let m = MazeLayout { width, height, cells, start };
        m.validate()?;
        Ok(m)
    }

    /// Check the layout: non-empty, `width * height` cells, start inside the grid on a free cell.
    pub fn validate(&self) -> Result<(), MazeError> {
        if self.width == 0 || self.height == 0 {
            return Err(MazeError::Empty);
        }
        if self.cells.len() != self.width * self.height {
            return Err(MazeError::Invalid(format!(
                "{} cells for a {}x{} grid (expected {})",
                self.cells.len(),
                self.width,
                self.height,
                self.width * self.height
            )));
        }
        let (x, y) = self.start;
        if x >= self.width || y >= self.height {
            return Err(MazeError::Invalid(format!(
                "start ({x}, {y}) lies outside the {}x{} grid",
                self.width, self.height
            )));
        }
        let c = self.cells[y * self.width + x];
        if c != Cell::Free {
            return Err(MazeError::Invalid(format!("start ({x}, {y}) is a {c:?} cell, not a free one")));
        }
        Ok(())
    }

    /// A `width x height` grid with walls on the outer ring and free cells inside, goals and lava at the given
    /// `(x, y)` cells.
    fn ringed(
        width: usize,
        height: usize,
        start: (usize, usize),
        goals: &[(usize, usize)],
        lava: &[(usize, usize)],
    ) -> Self {
        let mut cells = vec![Cell::Free; width * height];
        for y in 0..height {
            for x in 0..width {
                if x == 0 || y == 0 || x + 1 == width || y + 1 == height {
                    cells[y * width + x] = Cell::Wall;
                }
            }
        }
        for &(x, y) in goals {
            cells[y * width + x] = Cell::Goal;
        }
        for &(x, y) in lava {
            cells[y * width + x] = Cell::Lava;
        }
        let m = MazeLayout { width, height, cells, start };
        debug_assert!(m.validate().is_ok());
        m
    }

    /// The layout "original" of Figures 1 and 2: 9x9 with the wall ring, start (1,1), goals at (6,6), (6,2),
    /// (2,6), lava at (1,4), (2,4), (3,2), (4,2), (6,5), (7,5).
    pub fn original() -> Self {
        Self::ringed(9, 9, (1, 1), &[(6, 6), (6, 2), (2, 6)], &[(1, 4), (2, 4), (3, 2), (4, 2), (6, 5), (7, 5)])
    }

    /// The layout "lava bars" of appendix Figure 6: 9x9 with the wall ring, start (1,1), goals at (7,4), (2,7),
    /// (5,1), lava at (3,2), (3,3), (3,4), (5,5), (5,6), (5,7).
    pub fn lava_bars() -> Self {
        Self::ringed(9, 9, (1, 1), &[(7, 4), (2, 7), (5, 1)], &[(3, 2), (3, 3), (3, 4), (5, 5), (5, 6), (5, 7)])
    }

    /// Parse the text form. Trailing whitespace (including `\r`) on a line and blank lines before the first
    /// and after the last row are ignored; a blank line between rows is a ragged row.
    pub fn parse(text: &str) -> Result<Self, MazeError> {
        let lines: Vec<(usize, &str)> = text.lines().enumerate().map(|(i, l)| (i + 1, l.trim_end())).collect();
        let first = lines.iter().position(|(_, l)| !l.is_empty());
        let last = lines.iter().rposition(|(_, l)| !l.is_empty());
        match (first, last) {
            (Some(a), Some(b)) => Self::parse_rows(&lines[a..=b]),
            _ => Err(MazeError::Empty),
        }
    }

    /// Parse the rows of the JSON form (each string is one row, taken as is).
    pub fn from_grid<S: AsRef<str>>(grid: &[S]) -> Result<Self, MazeError> {
        let lines: Vec<(usize, &str)> = grid.iter().enumerate().map(|(i, l)| (i + 1, l.as_ref())).collect();
        Self::parse_rows(&lines)
    }

    fn parse_rows(lines: &[(usize, &str)]) -> Result<Self, MazeError> {
        let Some(&(first_line, first_row)) = lines.first() else {
            return Err(MazeError::Empty);
        };
        let width = first_row.chars().count();
        if width == 0 {
            return Err(MazeError::Empty);
        }
        let mut cells = Vec::with_capacity(width * lines.len());
        // (x, y, line, column) of the first start seen.
        let mut start: Option<(usize, usize, usize, usize)> = None;
        for (y, &(line, row)) in lines.iter().enumerate() {
            // Check characters before the length so that a stray character is reported as such.
            for (x, ch) in row.chars().enumerate() {
                let column = x + 1;
                if ch == 'S' {
                    if let Some((_, _, first_line, first_column)) = start {
                        return Err(MazeError::TwoStarts { line, column, first_line, first_column });
                    }
                    start = Some((x, y, line, column));
                    cells.push(Cell::Free);
                } else {
                    cells.push(Cell::from_char(ch).ok_or(MazeError::UnknownChar { line, column, ch })?);
                }
            }
            let found = row.chars().count();
            if found != width {
                return Err(MazeError::Ragged { line, found, first_line, expected: width });
            }
        }
        let (sx, sy, _, _) = start.ok_or(MazeError::NoStart)?;
        Ok(MazeLayout { width, height: lines.len(), cells, start: (sx, sy) })
    }

    fn text_rows(&self) -> Vec<String> {
        let s = self.start_state();
        (0..self.height)
            .map(|y| {
                (0..self.width)
                    .map(|x| {
                        let i = y * self.width + x;
                        if i == s {
                            'S'
                        } else {
                            self.cells[i].to_char()
                        }
                    })
                    .collect()
            })
            .collect()
    }

    /// The text form, one line per row, each ending in `\n`.
    pub fn to_text(&self) -> String {
        let mut out = String::with_capacity((self.width + 1) * self.height);
        for row in self.text_rows() {
            out.push_str(&row);
            out.push('\n');
        }
        out
    }

    /// Number of states (cells, walls included).
    pub fn n_states(&self) -> usize {
        self.width * self.height
    }

    /// The state of cell `(x, y)`: `y * width + x`. Panics outside the grid.
    pub fn state_of(&self, x: usize, y: usize) -> usize {
        assert!(x < self.width && y < self.height, "cell ({x}, {y}) outside the {}x{} grid", self.width, self.height);
        y * self.width + x
    }

    /// The cell `(x, y)` of state `s`.
    pub fn coords(&self, s: usize) -> (usize, usize) {
        (s % self.width, s / self.width)
    }

    /// The cell kind at `(x, y)`. Panics outside the grid.
    pub fn cell(&self, x: usize, y: usize) -> Cell {
        self.cells[self.state_of(x, y)]
    }

    /// The start state.
    pub fn start_state(&self) -> usize {
        self.state_of(self.start.0, self.start.1)
    }

    /// The states holding cells of kind `kind`, ascending.
    pub fn cells_of(&self, kind: Cell) -> Vec<usize> {
        (0..self.cells.len()).filter(|&s| self.cells[s] == kind).collect()
    }

    /// The states where an obstacle may be placed: free cells other than the start, ascending.
    pub fn free_cells(&self) -> Vec<usize> {
        let start = self.start_state();
        (0..self.cells.len()).filter(|&s| self.cells[s] == Cell::Free && s != start).collect()
    }

    /// The states holding obstacles, ascending.
    pub fn obstacles(&self) -> Vec<usize> {
        self.cells_of(Cell::Obstacle)
    }

    /// This layout with obstacles added on `states` (existing obstacles stay). Panics if a state is outside
    /// the grid or is neither a free non-start cell nor already an obstacle.
    pub fn with_obstacles(&self, states: &[usize]) -> MazeLayout {
        let mut m = self.clone();
        let start = self.start_state();
        for &s in states {
            assert!(s < m.cells.len(), "state {s} outside the grid ({} states)", m.cells.len());
            let c = m.cells[s];
            assert!(
                (c == Cell::Free && s != start) || c == Cell::Obstacle,
                "cannot place an obstacle on state {s} {:?}: it is {}",
                self.coords(s),
                if s == start { "the start".to_string() } else { format!("a {c:?} cell") }
            );
            m.cells[s] = Cell::Obstacle;
        }
        m
    }

    /// This layout with the obstacles on `states` removed (made free). Panics if a state holds no obstacle.
    pub fn without_obstacles(&self, states: &[usize]) -> MazeLayout {
        let mut m = self.clone();
        for &s in states {
            assert!(m.cells.get(s) == Some(&Cell::Obstacle), "state {s} holds no obstacle, so there is none to remove");
            m.cells[s] = Cell::Free;
        }
        m
    }

    /// The successor of `(s, a)` without slip: the neighbour in the move's direction, or `s` itself when that
    /// neighbour is off the grid or blocks. Blocking cells (walls, obstacles) never move: they are absorbing.
    pub fn step(&self, s: usize, a: usize) -> usize {
        if self.cells[s].blocks() {
            return s;
        }
        let (x, y) = self.coords(s);
        let m = ACTIONS[a];
        let nx = x as i64 + m.dx as i64;
        let ny = y as i64 + m.dy as i64;
        if nx < 0 || ny < 0 || nx >= self.width as i64 || ny >= self.height as i64 {
            return s;
        }
        let t = ny as usize * self.width + nx as usize;
        if self.cells[t].blocks() {
            s
        } else {
            t
        }
    }

    /// The transition function (sparse), with slip probability `slip` in `[0, 1]`: with probability `1 - slip`
    /// the intended move, with probability `slip` a uniformly chosen one of the four moves north/east/south/west
    /// (blocked moves stay in place). The slip applies to "stay" as well. Walls and obstacles are absorbing under
    /// every action. `slip = 0` gives one successor per row. Panics if `slip` is outside `[0, 1]`.
    pub fn transitions(&self, slip: f64) -> Transitions {
        assert!((0.0..=1.0).contains(&slip), "slip probability {slip} outside [0, 1]");
        let ns = self.n_states();
        let mut rows = Vec::with_capacity(ns * N_ACTIONS);
        for s in 0..ns {
            for a in 0..N_ACTIONS {
                if self.cells[s].blocks() {
                    rows.push(vec![(s, 1.0)]);
                    continue;
                }
                // At most five distinct successors: merge duplicates in a small list.
                let mut row: Vec<(usize, f64)> = Vec::with_capacity(5);
                let mut add = |t: usize, p: f64| {
                    if p == 0.0 {
                        return;
                    }
                    match row.iter_mut().find(|e| e.0 == t) {
                        Some(e) => e.1 += p,
                        None => row.push((t, p)),
                    }
                };
                add(self.step(s, a), 1.0 - slip);
                for d in [NORTH, EAST, SOUTH, WEST] {
                    add(self.step(s, d), slip / 4.0);
                }
                rows.push(row);
            }
        }
        Transitions::sparse(ns, N_ACTIONS, rows).expect("maze rows are valid distributions")
    }

    /// The state-only reward: `goal` on goal cells (+1 in the paper), `lava` on lava cells (paper -1, the
    /// authors' code -10), 0 elsewhere (walls and obstacles included).
    pub fn reward(&self, goal: f64, lava: f64) -> Vec<f64> {
        self.cells
            .iter()
            .map(|c| match c {
                Cell::Goal => goal,
                Cell::Lava => lava,
                _ => 0.0,
            })
            .collect()
    }

    /// Which states the agent can reach from the start through non-blocking cells (breadth-first search over
    /// the four moves; slip reaches no other cells).
    pub fn reachable(&self) -> Vec<bool> {
        let mut seen = vec![false; self.n_states()];
        let start = self.start_state();
        seen[start] = true;
        let mut queue = VecDeque::from([start]);
        while let Some(s) = queue.pop_front() {
            for d in [NORTH, EAST, SOUTH, WEST] {
                let t = self.step(s, d);
                if !seen[t] {
                    seen[t] = true;
                    queue.push_back(t);
                }
            }
        }
        seen
    }

    /// Whether some goal cell is reachable from the start.
    pub fn reachable_goal(&self) -> bool {
        let r = self.reachable();
        self.cells.iter().zip(&r).any(|(&c, &ok)| ok && c == Cell::Goal)
    }

    /// Domain randomisation: this layout with an obstacle placed on each free non-start cell independently with
    /// probability `p` (one uniform draw per free cell, in state order). May wall the start off (the weakness of
    /// domain randomisation that the paper points out).
    pub fn random_obstacles<R: Rng + ?Sized>(&self, p: f64, rng: &mut R) -> MazeLayout {
        self.random_obstacles_on(&self.free_cells(), p, rng)
    }

    fn random_obstacles_on<R: Rng + ?Sized>(&self, candidates: &[usize], p: f64, rng: &mut R) -> MazeLayout {
        let mut m = self.clone();
        for &s in candidates {
            if rng.random::<f64>() < p {
                m.cells[s] = Cell::Obstacle;
            }
        }
        m
    }

    /// The free cells other than the start's four neighbours, ascending: where [`Self::random_start_protected`]
    /// and [`Self::random_nonblocking`] may put obstacles.
    fn unprotected_free_cells(&self) -> Vec<usize> {
        let start = self.start_state();
        let protected: Vec<usize> = [NORTH, EAST, SOUTH, WEST].iter().map(|&d| self.step(start, d)).collect();
        self.free_cells().into_iter().filter(|s| !protected.contains(s)).collect()
    }

    /// A random maze that keeps the start's four neighbours free: an obstacle with probability `p` on each other
    /// free cell (one uniform draw per cell, in state order). It does not look at goals, so a goal may end up
    /// walled off: this is what environment design may use, since it knows where the start is but not which
    /// cells pay.
    pub fn random_start_protected<R: Rng + ?Sized>(&self, p: f64, rng: &mut R) -> MazeLayout {
        self.random_obstacles_on(&self.unprotected_free_cells(), p, rng)
    }

    /// A random "non-blocking" maze: [`Self::random_start_protected`] resampled until a goal is reachable from
    /// the start. After [`NONBLOCKING_ATTEMPTS`] failed draws (or at once if this layout's goals are already
    /// unreachable, as obstacles cannot help) it returns this layout unchanged. It reads the goal cells, so it
    /// is for held-out test mazes and fixed candidate sets, not for a designer that must infer the reward.
    pub fn random_nonblocking<R: Rng + ?Sized>(&self, p: f64, rng: &mut R) -> MazeLayout {
        if !self.reachable_goal() {
            return self.clone();
        }
        let candidates = self.unprotected_free_cells();
        for _ in 0..NONBLOCKING_ATTEMPTS {
            let m = self.random_obstacles_on(&candidates, p, rng);
            if m.reachable_goal() {
                return m;
            }
        }
        self.clone()
    }

    /// Candidate mazes for brute-force environment design: this layout named `"base"` first, then up to
    /// `n - 1` distinct random non-blocking mazes (distinct from each other and from the base), slot `i` using
    /// density `densities[(i - 1) % densities.len()]` and named `rand-{density}-{i}` (e.g. `rand-0.2-17`, `i`
    /// being its index in the returned list). A slot that yields no new maze within [`CANDIDATE_ATTEMPTS`] draws
    /// is skipped, so fewer than `n` mazes come back when distinct mazes run out (tiny grids, density 0).
    /// `n = 0` gives an empty list, empty `densities` only the base.
    pub fn candidate_mazes<R: Rng + ?Sized>(
        &self,
        n: usize,
        densities: &[f64],
        rng: &mut R,
    ) -> Vec<(String, MazeLayout)> {
        if n == 0 {
            return Vec::new();
        }
        let mut out = vec![("base".to_string(), self.clone())];
        if densities.is_empty() {
            return out;
        }
        let mut seen: HashSet<Vec<Cell>> = HashSet::from([self.cells.clone()]);
        for slot in 1..n {
            let d = densities[(slot - 1) % densities.len()];
            for _ in 0..CANDIDATE_ATTEMPTS {
                let m = self.random_nonblocking(d, rng);
                if seen.insert(m.cells.clone()) {
                    out.push((format!("rand-{d}-{}", out.len()), m));
                    break;
                }
            }
        }
        out
    }
}

/// A candidate set of named mazes (the first is the base), each compiled with slip probability `slip`.
/// Fails on an empty list, duplicate names or mazes of different sizes.
pub fn to_candidate_set(mazes: &[(String, MazeLayout)], slip: f64) -> Result<CandidateSet, EnvSetError> {
    let candidates = mazes
        .iter()
        .map(|(name, m)| Candidate { id: EnvId(name.clone()), transitions: Arc::new(m.transitions(slip)) })
        .collect();
    CandidateSet::new(candidates, 0)
}

/// Load a maze file: JSON ([`MazeFile`]) when its first non-blank character is `{`, the text form otherwise.
/// Errors read `FILE: line 3, column 5: unknown character 'x'` (JSON: `FILE: grid: line 3, ...`).
pub fn load_maze(path: &Path) -> Result<MazeLayout, FileError> {
    let text = read_text(path)?;
    if text.trim_start().starts_with('{') {
        let f: MazeFile = parse_json(path, &text)?;
        MazeLayout::from_grid(&f.grid).map_err(|e| FileError::new(path, format!("grid: {e}")))
    } else {
        MazeLayout::parse(&text).map_err(|e| FileError::new(path, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    const ORIGINAL: &str = "\
#########
#S......#
#..LL.G.#
#.......#
#LL.....#
#.....LL#
#.G...G.#
#.......#
#########
";

    const LAVA_BARS: &str = "\
#########
#S...G..#
#..L....#
#..L....#
#..L...G#
#....L..#
#....L..#
#.G..L..#
#########
";

    /// 4x4: ring of walls around a 2x2 interior; start (1,1) = state 5, goal (2,2) = state 10.
    fn tiny() -> MazeLayout {
        MazeLayout::parse("####\n#S.#\n#.G#\n####\n").unwrap()
    }

    #[test]
    fn presets_match_the_reference_coordinates() {
        let m = MazeLayout::original();
        assert_eq!((m.width, m.height, m.start, m.start_state()), (9, 9, (1, 1), 10));
        assert_eq!(m.to_text(), ORIGINAL);
        assert_eq!(m.cells_of(Cell::Goal), vec![24, 56, 60]); // (6,2), (2,6), (6,6)
        assert_eq!(m.cells_of(Cell::Lava), vec![21, 22, 37, 38, 51, 52]);
        let r = m.reward(1.0, -10.0);
        assert_eq!(r[60], 1.0); // (6,6)
        assert_eq!(r[6 * 9 + 2], 1.0);
        assert_eq!(r[4 * 9 + 1], -10.0);
        assert_eq!(r[0], 0.0); // wall
        assert_eq!(r.iter().filter(|&&x| x != 0.0).count(), 9);
        assert_eq!(r.iter().sum::<f64>(), 3.0 - 60.0);

        let b = MazeLayout::lava_bars();
        assert_eq!(b.to_text(), LAVA_BARS);
        let r = b.reward(1.0, -1.0);
        assert_eq!(r[4 * 9 + 7], 1.0); // (7,4) = 43
        assert_eq!(r[7 * 9 + 2], 1.0); // (2,7) = 65
        assert_eq!(r[14], 1.0); // (5,1)
        for s in [21, 30, 39, 50, 59, 68] {
            assert_eq!(r[s], -1.0, "state {s}");
        }
        assert!(m.reachable_goal() && b.reachable_goal());
        assert_eq!(m.free_cells().len(), 49 - 9 - 1);
        assert!(m.obstacles().is_empty());
    }

    #[test]
    fn tiny_grid_transitions_by_hand() {
        let m = tiny();
        assert_eq!(m.start_state(), 5);
        let t = m.transitions(0.0);
        assert!(t.is_sparse());
        assert_eq!((t.n_states(), t.n_actions(), t.nnz()), (16, 5, 80));
        // From the start: stay, north into the wall, east, south, west into the wall.
        let succ: Vec<Vec<(usize, f64)>> = (0..5).map(|a| t.row(5, a).entries()).collect();
        assert_eq!(succ, vec![vec![(5, 1.0)], vec![(5, 1.0)], vec![(6, 1.0)], vec![(9, 1.0)], vec![(5, 1.0)]]);
        assert_eq!(t.row(10, NORTH).entries(), vec![(6, 1.0)]);
        assert_eq!(t.row(10, WEST).entries(), vec![(9, 1.0)]);
        assert_eq!(t.row(10, EAST).entries(), vec![(10, 1.0)]);
        // Walls are absorbing.
        for a in 0..5 {
            assert_eq!(t.row(0, a).entries(), vec![(0, 1.0)]);
            assert_eq!(t.row(7, a).entries(), vec![(7, 1.0)]);
        }

        // Slip 0.2, east from the start: 0.8 east + 0.05 each of N (5), E (6), S (9), W (5).
        let t = m.transitions(0.2);
        t.validate(1e-12).unwrap();
        let row = t.row(5, EAST).entries();
        let p = |j: usize| row.iter().find(|e| e.0 == j).map_or(0.0, |e| e.1);
        assert!((p(5) - 0.1).abs() < 1e-12 && (p(6) - 0.85).abs() < 1e-12 && (p(9) - 0.05).abs() < 1e-12);
        assert!((row.iter().map(|e| e.1).sum::<f64>() - 1.0).abs() < 1e-12);
        // Stay slips too: 0.8 + 0.05 (N) + 0.05 (W) stay, 0.05 east, 0.05 south.
        let row = t.row(5, STAY).entries();
        assert_eq!(row.len(), 3);
        assert!((row.iter().find(|e| e.0 == 5).unwrap().1 - 0.9).abs() < 1e-12);
        assert_eq!(t.row(0, EAST).entries(), vec![(0, 1.0)]);
    }

    #[test]
    fn off_grid_and_obstacles_block() {
        // No wall ring: moving off the grid stays in place; an obstacle blocks and is absorbing.
        let m = MazeLayout::parse("So.\n..G\n").unwrap();
        assert_eq!(m.step(0, WEST), 0);
        assert_eq!(m.step(0, NORTH), 0);
        assert_eq!(m.step(0, EAST), 0); // obstacle at (1,0)
        assert_eq!(m.step(0, SOUTH), 3);
        assert_eq!(m.step(1, SOUTH), 1); // obstacles do not move
        assert_eq!(m.step(5, EAST), 5);
        assert_eq!(m.obstacles(), vec![1]);
        assert_eq!(m.free_cells(), vec![2, 3, 4]);
        let r = m.reachable();
        assert_eq!(r, vec![true, false, true, true, true, true]);
        assert!(m.reachable_goal());
    }

    #[test]
    fn obstacles_add_remove_and_reachability() {
        let m = tiny();
        // Blocking both neighbours of the start walls it off.
        let blocked = m.with_obstacles(&[6, 9]);
        assert_eq!(blocked.obstacles(), vec![6, 9]);
        assert!(!blocked.reachable_goal());
        let r = blocked.reachable();
        assert_eq!(r.iter().filter(|&&x| x).count(), 1);
        assert!(r[5]);
        let one = blocked.without_obstacles(&[9]);
        assert!(one.reachable_goal());
        assert_eq!(one.with_obstacles(&[6]), one, "adding an existing obstacle is a no-op");
        assert_eq!(one.to_text(), "####\n#So#\n#.G#\n####\n");
    }

    #[test]
    #[should_panic(expected = "the start")]
    fn no_obstacle_on_the_start() {
        tiny().with_obstacles(&[5]);
    }

    #[test]
    #[should_panic(expected = "Goal")]
    fn no_obstacle_on_a_goal() {
        tiny().with_obstacles(&[10]);
    }

    #[test]
    fn text_and_json_round_trip() {
        for m in [MazeLayout::original(), MazeLayout::lava_bars(), tiny().with_obstacles(&[6])] {
            assert_eq!(MazeLayout::parse(&m.to_text()).unwrap(), m);
            assert_eq!(m.to_text().parse::<MazeLayout>().unwrap(), m);
            let json = serde_json::to_string(&m).unwrap();
            assert!(json.starts_with("{\"grid\":[\"####"), "{json}");
            assert_eq!(serde_json::from_str::<MazeLayout>(&json).unwrap(), m);
        }
        // CRLF and surrounding blank lines are accepted.
        assert_eq!(MazeLayout::parse("\n####\r\n#S.#\r\n#.G#\r\n####\r\n\n").unwrap(), tiny());
        let json = r#"{"grid": ["S.", ".G"]}"#;
        let m: MazeLayout = serde_json::from_str(json).unwrap();
        assert_eq!((m.width, m.height, m.start), (2, 2, (0, 0)));
        assert!(serde_json::from_str::<MazeLayout>(r#"{"grid": ["S.", ".G"], "x": 1}"#).is_err());
    }

    #[test]
    fn parse_errors_are_clear() {
        let e = |t: &str| MazeLayout::parse(t).unwrap_err().to_string();
        assert_eq!(e("#####\n#S..#\n#..x#\n"), "line 3, column 4: unknown character 'x'");
        assert_eq!(e("####\n#S.#\n#..\n"), "line 3: 3 cells, but line 1 has 4 (rows must have equal length)");
        assert_eq!(e("####\n\n####\n"), "line 2: 0 cells, but line 1 has 4 (rows must have equal length)");
        assert_eq!(e("#..#\n#..#\n"), "no start cell 'S'");
        assert_eq!(e("#S.#\n#.S#\n"), "line 2, column 3: a second start cell 'S' (the first is at line 1, column 2)");
        assert_eq!(e("\n  \n"), "the grid is empty");
        assert_eq!(e(" S.\n"), "line 1, column 1: unknown character ' '");
        // A start not enclosed by walls is fine.
        assert!(MazeLayout::parse("S.G\n").is_ok());
        let e = MazeLayout::from_grid(&["S.", "G"]).unwrap_err();
        assert_eq!(e, MazeError::Ragged { line: 2, found: 1, first_line: 1, expected: 2 });
        let bad = MazeLayout { width: 2, height: 1, cells: vec![Cell::Wall, Cell::Free], start: (0, 0) };
        assert!(bad.validate().unwrap_err().to_string().contains("Wall"));
    }

    #[test]
    fn load_maze_reads_text_and_json() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.txt");
        std::fs::write(&p, ORIGINAL).unwrap();
        assert_eq!(load_maze(&p).unwrap(), MazeLayout::original());
        let j = dir.path().join("m.json");
        std::fs::write(&j, serde_json::to_string_pretty(&MazeLayout::lava_bars()).unwrap()).unwrap();
        assert_eq!(load_maze(&j).unwrap(), MazeLayout::lava_bars());
        std::fs::write(&p, "#S#\n#x#\n").unwrap();
        let e = load_maze(&p).unwrap_err().to_string();
        assert!(e.ends_with("m.txt: line 2, column 2: unknown character 'x'"), "{e}");
        std::fs::write(&j, r#"{"grid": ["S", "Q"]}"#).unwrap();
        let e = load_maze(&j).unwrap_err().to_string();
        assert!(e.ends_with("m.json: grid: line 2, column 1: unknown character 'Q'"), "{e}");
    }

    #[test]
    fn random_mazes_are_reproducible_and_respect_the_rules() {
        let base = MazeLayout::original();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let dr = base.random_obstacles(0.3, &mut rng);
        let again = base.random_obstacles(0.3, &mut ChaCha8Rng::seed_from_u64(7));
        assert_eq!(dr, again);
        // Obstacles only on free non-start cells; goals, lava and walls untouched.
        for s in dr.obstacles() {
            assert!(base.free_cells().contains(&s));
        }
        assert_eq!(dr.cells_of(Cell::Goal), base.cells_of(Cell::Goal));
        assert_eq!(base.random_obstacles(0.0, &mut rng), base);
        assert_eq!(base.random_obstacles(1.0, &mut rng).obstacles(), base.free_cells());

        for _ in 0..50 {
            let m = base.random_nonblocking(0.3, &mut rng);
            assert!(m.reachable_goal());
            for s in [11, 19] {
                assert_eq!(m.cells[s], Cell::Free, "start neighbour {s} stays free");
            }
        }
        // The start-protected draw is the non-blocking one's first draw, without the goal check.
        let mut r1 = ChaCha8Rng::seed_from_u64(11);
        let mut r2 = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..20 {
            let a = base.random_start_protected(0.3, &mut r1);
            for s in [11, 19] {
                assert_eq!(a.cells[s], Cell::Free, "start neighbour {s} stays free");
            }
            if a.reachable_goal() {
                assert_eq!(a, base.random_nonblocking(0.3, &mut r2));
            } else {
                r2 = r1.clone();
            }
        }
        // Goals relabelled as lava (none left): the same obstacles, so the draw never looks at the goals.
        let no_goals = MazeLayout::parse(&ORIGINAL.replace('G', "L")).unwrap();
        assert!(!no_goals.reachable_goal());
        for seed in 0..5 {
            let a = no_goals.random_start_protected(0.3, &mut ChaCha8Rng::seed_from_u64(seed));
            let b = base.random_start_protected(0.3, &mut ChaCha8Rng::seed_from_u64(seed));
            assert_eq!(a.obstacles(), b.obstacles());
            assert!(!a.obstacles().is_empty());
        }
        // Goals unreachable from the start: the base comes back.
        let walled = tiny().with_obstacles(&[6, 9]);
        assert_eq!(walled.random_nonblocking(0.5, &mut rng), walled);
    }

    #[test]
    fn candidate_mazes_are_distinct_and_named() {
        let base = MazeLayout::original();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let c = base.candidate_mazes(20, &[0.1, 0.2, 0.3], &mut rng);
        assert_eq!(c.len(), 20);
        assert_eq!(c[0], ("base".to_string(), base.clone()));
        assert_eq!(c[1].0, "rand-0.1-1");
        assert_eq!(c[2].0, "rand-0.2-2");
        assert_eq!(c[3].0, "rand-0.3-3");
        assert_eq!(c[17].0, "rand-0.2-17");
        assert_eq!(c[18].0, "rand-0.3-18");
        let distinct: HashSet<&Vec<Cell>> = c.iter().map(|(_, m)| &m.cells).collect();
        assert_eq!(distinct.len(), 20);
        assert!(c.iter().all(|(_, m)| m.reachable_goal()));
        assert_eq!(c, base.candidate_mazes(20, &[0.1, 0.2, 0.3], &mut ChaCha8Rng::seed_from_u64(3)));

        let set = to_candidate_set(&c, 0.0).unwrap();
        assert_eq!(set.len(), 20);
        assert_eq!(set.base().id.0, "base");
        assert_eq!(*set.base().transitions, base.transitions(0.0));

        // Distinct mazes run out: the tiny grid's only free cells are the start's neighbours, which stay free.
        let few = tiny().candidate_mazes(5, &[0.5], &mut rng);
        assert_eq!(few.len(), 1);
        assert!(base.candidate_mazes(0, &[0.1], &mut rng).is_empty());
        assert_eq!(base.candidate_mazes(5, &[], &mut rng).len(), 1);
        assert!(to_candidate_set(&[], 0.0).is_err());
    }

    fn arb_layout() -> impl Strategy<Value = MazeLayout> {
        (1usize..7, 1usize..7)
            .prop_flat_map(|(w, h)| {
                let cells = proptest::collection::vec(
                    prop_oneof![
                        3 => Just(Cell::Free),
                        1 => Just(Cell::Wall),
                        1 => Just(Cell::Obstacle),
                        1 => Just(Cell::Goal),
                        1 => Just(Cell::Lava)
                    ],
                    w * h,
                );
                (Just(w), Just(h), cells, 0..w, 0..h)
            })
            .prop_map(|(w, h, mut cells, x, y)| {
                cells[y * w + x] = Cell::Free;
                MazeLayout::new(w, h, cells, (x, y)).unwrap()
            })
    }

    proptest! {
        #[test]
        fn prop_rows_are_distributions_and_text_round_trips(m in arb_layout(), slip in 0.0f64..=1.0) {
            let t = m.transitions(slip);
            prop_assert!(t.validate(1e-12).is_ok());
            for s in 0..m.n_states() {
                for a in 0..N_ACTIONS {
                    for (j, _) in t.row(s, a).entries() {
                        // Only the cell itself or a non-blocking 4-neighbour.
                        let (x, y) = m.coords(s);
                        let (u, v) = m.coords(j);
                        prop_assert!(j == s || (x.abs_diff(u) + y.abs_diff(v) == 1 && !m.cells[j].blocks()));
                    }
                }
            }
            prop_assert_eq!(MazeLayout::parse(&m.to_text()).unwrap(), m);
        }
    }
}
