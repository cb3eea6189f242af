//! The scratch of a step: every buffer the stages of [`super::world::World::step`]
//! share, kept between steps, and the constraint rows they build and solve.

use rapier3d::glamx::DVec3;

/// The buffers of one step, kept between steps so that stepping does not allocate.
#[derive(Debug, Clone, Default)]
pub(super) struct Workspace {
    /// Angular velocity of each body.
    pub w: Vec<DVec3>,
    /// Linear velocity of each body's centre of mass.
    pub v: Vec<DVec3>,
    /// Angular bias acceleration of each body (the part not due to ν̇).
    pub alpha: Vec<DVec3>,
    /// Linear bias acceleration of each body's centre of mass.
    pub acc: Vec<DVec3>,
    /// The mass matrix, then its Cholesky factor (n×n, row-major).
    pub mass: Vec<f64>,
    /// Generalized forces, then accelerations.
    pub f: Vec<f64>,
    /// Velocities of the step being taken.
    pub nu: Vec<f64>,
    /// Contact and limit rows; the first `num_rows` are this step's, the rest kept for
    /// their buffers.
    pub rows: Vec<Row>,
    /// Rows in use.
    pub num_rows: usize,
}

impl Workspace {
    /// Buffers for a tree of `bodies` bodies and `dofs` velocities whose steps need at
    /// most `max_rows` rows (three per contact point, two per joint), each touching at
    /// most `dofs` columns: every row is there from the start, so no step allocates.
    pub(super) fn new(bodies: usize, dofs: usize, max_rows: usize) -> Self {
        Self {
            w: vec![DVec3::ZERO; bodies],
            v: vec![DVec3::ZERO; bodies],
            alpha: vec![DVec3::ZERO; bodies],
            acc: vec![DVec3::ZERO; bodies],
            mass: vec![0.0; dofs * dofs],
            f: vec![0.0; dofs],
            nu: vec![0.0; dofs],
            rows: (0..max_rows).map(|_| Row::with_capacity(dofs)).collect(),
            num_rows: 0,
        }
    }
}

/// A unilateral constraint row: `J·ν ≥ target`, impulse `λ ≥ 0`, or a friction row tied
/// to the normal before it.
#[derive(Debug, Clone)]
pub(super) struct Row {
    /// Columns of ν this row touches and its coefficients there.
    pub(super) cols: Vec<(usize, f64)>,
    /// M̃⁻¹ Jᵀ, dense.
    pub(super) minv_jt: Vec<f64>,
    /// J M̃⁻¹ Jᵀ.
    pub(super) inv_diag: f64,
    /// The least velocity along the row.
    pub(super) target: f64,
    /// The impulse the solver has applied along it (N·s, or N·m·s for a limit).
    pub(super) impulse: f64,
    pub(super) kind: RowKind,
}

/// What a row constrains.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum RowKind {
    /// A normal or a joint limit; `body` is the body whose point it is (for contact
    /// reports), `usize::MAX` for a limit.
    Unilateral { body: usize },
    /// The first of two friction rows after the normal at `normal`.
    FrictionX { normal: usize, mu: f64 },
    /// The second.
    FrictionY,
}

impl Row {
    /// An empty row with room for `dofs` columns.
    pub(super) fn with_capacity(dofs: usize) -> Self {
        Row { cols: Vec::with_capacity(dofs), minv_jt: Vec::with_capacity(dofs), inv_diag: 0.0, target: 0.0, impulse: 0.0, kind: RowKind::FrictionY }
    }

    /// The body whose ground contact this row's normal is; `None` for limits and friction.
    pub(super) fn body(&self) -> Option<usize> {
        match self.kind {
            RowKind::Unilateral { body } if body != usize::MAX => Some(body),
            _ => None,
        }
    }

    /// Makes this row's buffers hold a new row, keeping their allocations.
    pub(super) fn reset(&mut self, target: f64, kind: RowKind) {
        self.cols.clear();
        self.inv_diag = 0.0;
        self.target = target;
        self.impulse = 0.0;
        self.kind = kind;
    }
}
