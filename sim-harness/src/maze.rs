//! Maze maps, cell geometry, evaluation tasks and the BFS oracle (`ogbench/locomaze/maze.py`).

use serde::Serialize;

/// A grid cell `(i, j)`: row `i` runs along y, column `j` along x.
pub type Cell = (usize, usize);

/// Side of one maze cell (`maze_unit`).
pub const MAZE_UNIT: f64 = 4.0;
/// Wall height factor (`maze_height`): walls are `MAZE_HEIGHT * MAZE_UNIT` = 2.0 tall.
pub const MAZE_HEIGHT: f64 = 0.5;
/// `offset_x = offset_y`: cell (1, 1) sits at the origin.
pub const OFFSET: f64 = 4.0;
/// Start and goal noise half-width per axis: U(-1, 1) * maze_unit / 4.
pub const XY_NOISE: f64 = MAZE_UNIT / 4.0;

/// The three maze layouts used by the LAVL datasets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum MazeSize {
    /// 8 x 8.
    Medium,
    /// 9 x 12.
    Large,
    /// 12 x 16.
    Giant,
}

impl MazeSize {
    /// Every size, in OGBench order.
    pub const ALL: [MazeSize; 3] = [MazeSize::Medium, MazeSize::Large, MazeSize::Giant];

    /// The name used in env ids.
    pub fn name(self) -> &'static str {
        match self {
            MazeSize::Medium => "medium",
            MazeSize::Large => "large",
            MazeSize::Giant => "giant",
        }
    }

    /// Parses the env-id component (`medium`, `large`, `giant`).
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == s)
    }
}

const MEDIUM: [&str; 8] = [
    "11111111", "10011001", "10010001", "11000111", "10010001", "10100101", "10001001", "11111111",
];
const LARGE: [&str; 9] = [
    "111111111111",
    "100001000001",
    "101101010101",
    "100000010001",
    "101111011101",
    "100101000001",
    "110101010111",
    "100100010001",
    "111111111111",
];
const GIANT: [&str; 12] = [
    "1111111111111111",
    "1010000001100001",
    "1010110101001101",
    "1000100100010001",
    "1011101111110101",
    "1000100010000101",
    "1110101001010111",
    "1000100100010001",
    "1010101111110101",
    "1011100010001101",
    "1000001000100001",
    "1111111111111111",
];

/// A wall block as it is appended to the MJCF world body.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Wall {
    /// Cell of the block.
    pub cell: Cell,
    /// Box centre.
    pub pos: [f64; 3],
    /// Box half-sizes.
    pub half_size: [f64; 3],
}

/// A maze: its map and everything derived from it.
#[derive(Clone, Debug)]
pub struct Maze {
    size: MazeSize,
    /// `map[i][j]`: true for a wall.
    map: Vec<Vec<bool>>,
}

impl Maze {
    /// Builds the maze of a given size.
    pub fn new(size: MazeSize) -> Self {
        let rows: &[&str] = match size {
            MazeSize::Medium => &MEDIUM,
            MazeSize::Large => &LARGE,
            MazeSize::Giant => &GIANT,
        };
        let map = rows
            .iter()
            .map(|r| r.bytes().map(|b| b == b'1').collect())
            .collect();
        Maze { size, map }
    }

    /// The maze size.
    pub fn size(&self) -> MazeSize {
        self.size
    }

    /// Number of rows (y extent).
    pub fn rows(&self) -> usize {
        self.map.len()
    }

    /// Number of columns (x extent).
    pub fn cols(&self) -> usize {
        self.map[0].len()
    }

    /// True when `(i, j)` is inside the map and free.
    pub fn is_free(&self, i: i64, j: i64) -> bool {
        i >= 0
            && j >= 0
            && (i as usize) < self.rows()
            && (j as usize) < self.cols()
            && !self.map[i as usize][j as usize]
    }

    /// True when `(i, j)` is a wall cell.
    pub fn is_wall(&self, cell: Cell) -> bool {
        self.map[cell.0][cell.1]
    }

    /// Cell centre: x = 4 j - 4, y = 4 i - 4.
    pub fn ij_to_xy(cell: Cell) -> [f64; 2] {
        [
            cell.1 as f64 * MAZE_UNIT - OFFSET,
            cell.0 as f64 * MAZE_UNIT - OFFSET,
        ]
    }

    /// Cell containing `xy`, with Python `int()` truncation (towards zero) as OGBench does, so
    /// positions just outside the map's left/bottom edge still map to row/column 0.
    pub fn xy_to_ij(xy: [f64; 2]) -> (i64, i64) {
        let i = ((xy[1] + OFFSET + 0.5 * MAZE_UNIT) / MAZE_UNIT).trunc() as i64;
        let j = ((xy[0] + OFFSET + 0.5 * MAZE_UNIT) / MAZE_UNIT).trunc() as i64;
        (i, j)
    }

    /// All free cells in row-major order.
    pub fn free_cells(&self) -> Vec<Cell> {
        let mut out = Vec::new();
        for i in 0..self.rows() {
            for j in 0..self.cols() {
                if !self.map[i][j] {
                    out.push((i, j));
                }
            }
        }
        out
    }

    /// Free cells that are not straight corridor cells (`generate_locomaze.py`): goal cells of the
    /// navigate datasets.
    pub fn vertex_cells(&self) -> Vec<Cell> {
        self.free_cells()
            .into_iter()
            .filter(|&(i, j)| {
                let f = |di: i64, dj: i64| self.is_free(i as i64 + di, j as i64 + dj);
                let vertical_corridor = f(-1, 0) && f(1, 0) && !f(0, -1) && !f(0, 1);
                let horizontal_corridor = f(0, -1) && f(0, 1) && !f(-1, 0) && !f(1, 0);
                !(vertical_corridor || horizontal_corridor)
            })
            .collect()
    }

    /// BFS distances (in cell steps) from `from` over free cells, 4-neighbourhood; -1 where
    /// unreached. Like OGBench, the start cell gets 0 even if it is a wall.
    pub fn bfs(&self, from: Cell) -> Vec<Vec<i32>> {
        self.bfs_discovery(from).0
    }

    /// Cells at BFS distance exactly `d` from `from`, in BFS discovery order (the stitch goal
    /// candidates of `generate_locomaze.py`, which appends them as they are discovered).
    pub fn cells_at_distance(&self, from: Cell, d: i32) -> Vec<Cell> {
        let (dist, order) = self.bfs_discovery(from);
        order
            .into_iter()
            .filter(|&(i, j)| dist[i][j] == d)
            .collect()
    }

    /// Breadth-first search over free cells from `from`: every cell's distance (-1 where
    /// unreachable) and the cells in the order they were discovered (`from` not among them).
    fn bfs_discovery(&self, from: Cell) -> (Vec<Vec<i32>>, Vec<Cell>) {
        let mut dist = vec![vec![-1i32; self.cols()]; self.rows()];
        let mut order = Vec::new();
        if from.0 >= self.rows() || from.1 >= self.cols() {
            return (dist, order);
        }
        dist[from.0][from.1] = 0;
        let mut queue = std::collections::VecDeque::from([from]);
        while let Some((i, j)) = queue.pop_front() {
            for (di, dj) in NEIGHBOURS {
                let (ni, nj) = (i as i64 + di, j as i64 + dj);
                if self.is_free(ni, nj) && dist[ni as usize][nj as usize] == -1 {
                    let cell = (ni as usize, nj as usize);
                    dist[cell.0][cell.1] = dist[i][j] + 1;
                    queue.push_back(cell);
                    order.push(cell);
                }
            }
        }
        (dist, order)
    }

    /// The oracle subgoal (`get_oracle_subgoal`): centre of the neighbour of the agent's cell with
    /// the strictly smallest BFS distance to the goal cell, scanned in the order up, left, down,
    /// right (in (di, dj)); the agent's own cell when none is smaller. An agent outside the map
    /// (impossible behind the walls) gets its own position back.
    pub fn oracle_subgoal(&self, xy: [f64; 2], goal_xy: [f64; 2]) -> [f64; 2] {
        let (si, sj) = Self::xy_to_ij(xy);
        let (gi, gj) = Self::xy_to_ij(goal_xy);
        let inside = |i: i64, j: i64| {
            i >= 0 && j >= 0 && (i as usize) < self.rows() && (j as usize) < self.cols()
        };
        if !inside(si, sj) || !inside(gi, gj) {
            return xy;
        }
        let dist = self.bfs((gi as usize, gj as usize));
        let mut best = (si as usize, sj as usize);
        for (di, dj) in NEIGHBOURS {
            let (ni, nj) = (si + di, sj + dj);
            if self.is_free(ni, nj) && dist[ni as usize][nj as usize] < dist[best.0][best.1] {
                best = (ni as usize, nj as usize);
            }
        }
        Self::ij_to_xy(best)
    }

    /// The point `length` along the oracle's path from `xy` to `goal_xy`: towards the oracle
    /// subgoal, then from cell centre to cell centre, and to the goal point itself inside the
    /// goal cell (where the path ends: a shorter path gives the goal).
    pub fn oracle_path_point(&self, xy: [f64; 2], goal_xy: [f64; 2], length: f64) -> [f64; 2] {
        let (mut p, mut left) = (xy, length);
        let goal_cell = Self::xy_to_ij(goal_xy);
        // Each leg ends on a new cell's centre, so a path visits at most every cell once.
        for _ in 0..=self.rows() * self.cols() {
            let target = if Self::xy_to_ij(p) == goal_cell {
                goal_xy
            } else {
                self.oracle_subgoal(p, goal_xy)
            };
            let (dx, dy) = (target[0] - p[0], target[1] - p[1]);
            let d = dx.hypot(dy);
            if d >= left && d > 0.0 {
                return [p[0] + dx / d * left, p[1] + dy / d * left];
            }
            if target == goal_xy || d == 0.0 {
                return target;
            }
            left -= d;
            p = target;
        }
        p
    }

    /// The five evaluation tasks `(init cell, goal cell)` (`set_tasks`).
    pub fn tasks(&self) -> [(Cell, Cell); 5] {
        #[rustfmt::skip]
        const TASKS: [[(Cell, Cell); 5]; 3] = [
            // medium
            [((1, 1), (6, 6)), ((6, 1), (1, 6)), ((5, 3), (4, 2)), ((6, 5), (6, 1)), ((2, 6), (1, 1))],
            // large
            [((1, 1), (7, 10)), ((5, 4), (7, 1)), ((7, 4), (1, 10)), ((3, 8), (5, 4)), ((1, 1), (5, 4))],
            // giant
            [((1, 1), (10, 14)), ((1, 14), (10, 1)), ((8, 14), (1, 1)), ((8, 3), (5, 12)), ((5, 9), (3, 8))],
        ];
        TASKS[match self.size {
            MazeSize::Medium => 0,
            MazeSize::Large => 1,
            MazeSize::Giant => 2,
        }]
    }

    /// Wall boxes in row-major order (the order of `update_tree`, which fixes MuJoCo's geom order).
    pub fn walls(&self) -> Vec<Wall> {
        let half_h = MAZE_HEIGHT / 2.0 * MAZE_UNIT;
        let mut out = Vec::new();
        for i in 0..self.rows() {
            for j in 0..self.cols() {
                if self.map[i][j] {
                    let [x, y] = Self::ij_to_xy((i, j));
                    out.push(Wall {
                        cell: (i, j),
                        pos: [x, y, half_h],
                        half_size: [MAZE_UNIT / 2.0, MAZE_UNIT / 2.0, half_h],
                    });
                }
            }
        }
        out
    }

    /// Floor plane centre and size: centre (2(W-3), 2(H-3), 0), size (2W, 2H, 0.2).
    pub fn floor(&self) -> ([f64; 3], [f64; 3]) {
        let (w, h) = (self.cols() as f64, self.rows() as f64);
        (
            [2.0 * (w - 3.0), 2.0 * (h - 3.0), 0.0],
            [2.0 * w, 2.0 * h, 0.2],
        )
    }

    /// World-space bounding box of the whole map (walls included): (x_min, x_max, y_min, y_max).
    pub fn bounds(&self) -> (f64, f64, f64, f64) {
        let half = MAZE_UNIT / 2.0;
        (
            -OFFSET - half,
            (self.cols() as f64 - 1.0) * MAZE_UNIT - OFFSET + half,
            -OFFSET - half,
            (self.rows() as f64 - 1.0) * MAZE_UNIT - OFFSET + half,
        )
    }
}

/// BFS / oracle neighbour order (di, dj), as in OGBench.
const NEIGHBOURS: [(i64, i64); 4] = [(-1, 0), (0, -1), (1, 0), (0, 1)];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_match_spec() {
        // docs/ogbench.md 1.1: free / vertex cells.
        for (size, free, vertex) in [
            (MazeSize::Medium, 26, 21),
            (MazeSize::Large, 46, 22),
            (MazeSize::Giant, 86, 46),
        ] {
            let m = Maze::new(size);
            assert_eq!(m.free_cells().len(), free, "{size:?} free");
            assert_eq!(m.vertex_cells().len(), vertex, "{size:?} vertex");
        }
    }

    #[test]
    fn task_path_lengths_match_spec() {
        // docs/ogbench.md 1.6: BFS path lengths of the five tasks.
        for (size, lens) in [
            (MazeSize::Medium, [10, 10, 6, 10, 8]),
            (MazeSize::Large, [15, 19, 12, 14, 15]),
            (MazeSize::Giant, [30, 26, 30, 26, 17]),
        ] {
            let m = Maze::new(size);
            for (k, (init, goal)) in m.tasks().into_iter().enumerate() {
                let d = m.bfs(goal);
                assert_eq!(d[init.0][init.1], lens[k], "{size:?} task {}", k + 1);
            }
        }
    }

    #[test]
    fn every_cell_has_a_stitch_goal() {
        for size in MazeSize::ALL {
            let m = Maze::new(size);
            for c in m.free_cells() {
                assert!(!m.cells_at_distance(c, 4).is_empty(), "{size:?} {c:?}");
            }
        }
    }

    #[test]
    fn xy_cell_roundtrip() {
        assert_eq!(Maze::xy_to_ij([0.0, 0.0]), (1, 1));
        assert_eq!(Maze::xy_to_ij([1.99, -1.99]), (1, 1));
        assert_eq!(Maze::xy_to_ij([2.01, 6.01]), (3, 2));
        assert_eq!(Maze::ij_to_xy((3, 2)), [4.0, 8.0]);
    }

    #[test]
    fn oracle_path_point_follows_the_oracle_to_the_goal() {
        let m = Maze::new(MazeSize::Medium);
        let close = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]) < 1e-9;
        let start = Maze::ij_to_xy((1, 1));
        let goal = [20.3, 19.6]; // in cell (6, 6)
        let next = m.oracle_subgoal(start, goal);
        // Short: straight towards the oracle subgoal.
        let p = m.oracle_path_point(start, goal, 1.5);
        let d = (next[0] - start[0]) / 4.0;
        let e = (next[1] - start[1]) / 4.0;
        assert!(close(p, [start[0] + 1.5 * d, start[1] + 1.5 * e]), "{p:?}");
        // Past a cell centre: the rest of the length from that centre (a whole leg is 4 units).
        assert!(close(
            m.oracle_path_point(start, goal, 5.5),
            m.oracle_path_point(next, goal, 1.5)
        ));
        // Longer than the path: the goal point itself.
        assert_eq!(m.oracle_path_point(start, goal, 1000.0), goal);
        // Inside the goal cell: towards the goal point, not the cell centre.
        let inside = [21.0, 20.0];
        let p = m.oracle_path_point(inside, goal, 0.1);
        let n = (goal[0] - inside[0]).hypot(goal[1] - inside[1]);
        assert!(close(
            p,
            [
                inside[0] + 0.1 * (goal[0] - inside[0]) / n,
                inside[1] + 0.1 * (goal[1] - inside[1]) / n
            ]
        ));
    }
}
