//! Plane geometry for SMAC-lite: 2-D vectors and axis-aligned rectangles.
//!
//! The world is the plane with x pointing east and y north; lengths are in map cells.

use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub};

/// A point or a vector of the plane (positions in cells, velocities in cells per second).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Vec2 {
    /// East component.
    pub x: f64,
    /// North component.
    pub y: f64,
}

impl Vec2 {
    /// The zero vector.
    pub const ZERO: Vec2 = Vec2 { x: 0.0, y: 0.0 };

    /// The vector `(x, y)`.
    #[must_use]
    pub const fn new(x: f64, y: f64) -> Self {
        Vec2 { x, y }
    }

    /// Dot product `a·b = a_x b_x + a_y b_y`.
    #[must_use]
    pub fn dot(self, b: Vec2) -> f64 {
        self.x * b.x + self.y * b.y
    }

    /// Determinant `det(a, b) = a_x b_y − a_y b_x`: positive iff `b` points to the left of `a`.
    #[must_use]
    pub fn det(self, b: Vec2) -> f64 {
        self.x * b.y - self.y * b.x
    }

    /// Squared length `|a|²`.
    #[must_use]
    pub fn norm_sq(self) -> f64 {
        self.dot(self)
    }

    /// Length `|a|`.
    #[must_use]
    pub fn norm(self) -> f64 {
        self.norm_sq().sqrt()
    }

    /// `a / |a|` (not finite for the zero vector; callers check first).
    #[must_use]
    pub fn normalized(self) -> Vec2 {
        self / self.norm()
    }

    /// Distance `|a − b|`.
    #[must_use]
    pub fn distance(self, b: Vec2) -> f64 {
        (self - b).norm()
    }

    /// Whether both components are finite.
    #[must_use]
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite()
    }
}

impl Add for Vec2 {
    type Output = Vec2;
    fn add(self, b: Vec2) -> Vec2 {
        Vec2::new(self.x + b.x, self.y + b.y)
    }
}

impl AddAssign for Vec2 {
    fn add_assign(&mut self, b: Vec2) {
        self.x += b.x;
        self.y += b.y;
    }
}

impl Sub for Vec2 {
    type Output = Vec2;
    fn sub(self, b: Vec2) -> Vec2 {
        Vec2::new(self.x - b.x, self.y - b.y)
    }
}

impl Neg for Vec2 {
    type Output = Vec2;
    fn neg(self) -> Vec2 {
        Vec2::new(-self.x, -self.y)
    }
}

impl Mul<f64> for Vec2 {
    type Output = Vec2;
    fn mul(self, k: f64) -> Vec2 {
        Vec2::new(self.x * k, self.y * k)
    }
}

impl Div<f64> for Vec2 {
    type Output = Vec2;
    fn div(self, k: f64) -> Vec2 {
        Vec2::new(self.x / k, self.y / k)
    }
}

/// An axis-aligned rectangle `[x0, x1] × [y0, y1]`: an impassable ORCA obstacle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rect {
    /// West edge.
    pub x0: f64,
    /// South edge.
    pub y0: f64,
    /// East edge.
    pub x1: f64,
    /// North edge.
    pub y1: f64,
}

/// Unit directions of the edges of a [`Rect`]: edge `k` runs from vertex `k` to `k + 1`
/// (east, north, west, south), so the polygon is counter-clockwise.
pub const EDGE_DIRECTIONS: [Vec2; 4] = [
    Vec2::new(1.0, 0.0),
    Vec2::new(0.0, 1.0),
    Vec2::new(-1.0, 0.0),
    Vec2::new(0.0, -1.0),
];

impl Rect {
    /// The rectangle `[x0, x1] × [y0, y1]`.
    #[must_use]
    pub const fn new(x0: f64, y0: f64, x1: f64, y1: f64) -> Self {
        Rect { x0, y0, x1, y1 }
    }

    /// The counter-clockwise vertices `V0 = (x0, y0)`, `V1 = (x1, y0)`, `V2 = (x1, y1)`,
    /// `V3 = (x0, y1)`; edge `k` runs `V_k → V_{k+1}` along [`EDGE_DIRECTIONS`]`[k]`.
    #[must_use]
    pub fn vertices(&self) -> [Vec2; 4] {
        [
            Vec2::new(self.x0, self.y0),
            Vec2::new(self.x1, self.y0),
            Vec2::new(self.x1, self.y1),
            Vec2::new(self.x0, self.y1),
        ]
    }

    /// Euclidean distance from `p` to the rectangle (0 inside or on it).
    #[must_use]
    pub fn distance(&self, p: Vec2) -> f64 {
        let dx = (self.x0 - p.x).max(0.0).max(p.x - self.x1);
        let dy = (self.y0 - p.y).max(0.0).max(p.y - self.y1);
        dx.hypot(dy)
    }
}
