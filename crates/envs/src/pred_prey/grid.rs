//! The bounded grid of predator–prey: positions, actions and the occupancy array.

use serde::Serialize;

/// A cell `(row, col)`, row 0 at the top, col 0 at the left.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub struct Pos {
    /// Row, growing downwards.
    pub row: usize,
    /// Column, growing to the right.
    pub col: usize,
}

impl Pos {
    /// The cell at `(row, col)`.
    #[must_use]
    pub const fn new(row: usize, col: usize) -> Self {
        Pos { row, col }
    }
}

/// The six local actions of a predator, with their indices in the action space.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Action {
    /// 0: `col + 1`.
    Right = 0,
    /// 1: `row + 1`.
    Down = 1,
    /// 2: `col − 1`.
    Left = 2,
    /// 3: `row − 1`.
    Up = 3,
    /// 4: do nothing (always available; a frozen agent's only action).
    Stay = 4,
    /// 5: try to capture an orthogonally adjacent prey.
    Catch = 5,
}

impl Action {
    /// Number of actions.
    pub const COUNT: usize = 6;

    /// Every action in index order.
    pub const ALL: [Action; Action::COUNT] = [
        Action::Right,
        Action::Down,
        Action::Left,
        Action::Up,
        Action::Stay,
        Action::Catch,
    ];

    /// The four moves, in index order; also the order in which neighbours are listed.
    pub const MOVES: [Action; 4] = [Action::Right, Action::Down, Action::Left, Action::Up];

    /// The action's index in the action space.
    #[must_use]
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The action with index `i`, if any.
    #[must_use]
    pub fn from_index(i: usize) -> Option<Action> {
        Action::ALL.get(i).copied()
    }

    /// `(Δrow, Δcol)` of a move; `None` for stay and catch.
    #[must_use]
    pub const fn delta(self) -> Option<(isize, isize)> {
        match self {
            Action::Right => Some((0, 1)),
            Action::Down => Some((1, 0)),
            Action::Left => Some((0, -1)),
            Action::Up => Some((-1, 0)),
            Action::Stay | Action::Catch => None,
        }
    }
}

/// What stands on a cell.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Occupant {
    /// Nothing.
    Empty,
    /// The live (not frozen) agent with this index.
    Agent(u32),
    /// The live (not captured) prey with this index.
    Prey(u32),
}

/// The occupancy array: one [`Occupant`] per cell, row-major.
#[derive(Clone, Debug)]
pub(crate) struct Grid {
    rows: usize,
    cols: usize,
    cells: Vec<Occupant>,
}

impl Grid {
    pub(crate) fn new(rows: usize, cols: usize) -> Self {
        Grid {
            rows,
            cols,
            cells: vec![Occupant::Empty; rows * cols],
        }
    }

    pub(crate) fn rows(&self) -> usize {
        self.rows
    }

    pub(crate) fn cols(&self) -> usize {
        self.cols
    }

    pub(crate) fn n_cells(&self) -> usize {
        self.cells.len()
    }

    pub(crate) fn contains(&self, p: Pos) -> bool {
        p.row < self.rows && p.col < self.cols
    }

    pub(crate) fn index(&self, p: Pos) -> usize {
        p.row * self.cols + p.col
    }

    pub(crate) fn pos_of(&self, index: usize) -> Pos {
        Pos::new(index / self.cols, index % self.cols)
    }

    pub(crate) fn get(&self, p: Pos) -> Occupant {
        self.cells[self.index(p)]
    }

    pub(crate) fn set(&mut self, p: Pos, o: Occupant) {
        let i = self.index(p);
        self.cells[i] = o;
    }

    pub(crate) fn clear(&mut self) {
        self.cells.fill(Occupant::Empty);
    }

    /// The cell one move away from `p`, if it is inside the grid.
    pub(crate) fn neighbour(&self, p: Pos, move_: Action) -> Option<Pos> {
        let (dr, dc) = move_.delta()?;
        let row = p.row.checked_add_signed(dr)?;
        let col = p.col.checked_add_signed(dc)?;
        let q = Pos::new(row, col);
        self.contains(q).then_some(q)
    }
}
