//! The scratch of a step: every buffer the stages of [`super::world::World::step`]
//! share, kept between steps, and the constraint rows they build and solve.

use super::factor::TreeMatrix;
use rapier3d::glamx::{DMat3, DVec3};

/// A subtree's inertia and bias wrench about the root origin, in world axes.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Composite {
    /// Mass (kg).
    pub mass: f64,
    /// First moment: mass times the centre of mass's offset from the root origin.
    pub moment: DVec3,
    /// Rotational inertia about the root origin.
    pub inertia: DMat3,
    /// Bias force: m (a_bias − g) − external, summed.
    pub force: DVec3,
    /// Bias torque about the root origin.
    pub torque: DVec3,
}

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
    /// Each body's own inertia and bias wrench, then its subtree's.
    pub composite: Vec<Composite>,
    /// The mass matrix, then its factor.
    pub mass: TreeMatrix,
    /// Generalized forces, then accelerations.
    pub f: Vec<f64>,
    /// Velocities of the step being taken.
    pub nu: Vec<f64>,
    /// L⁻ᵀ Jᵀ λ over this step's rows: the contact impulses in the factor's coordinates.
    pub impulse_lt: Vec<f64>,
    /// Contact and limit rows; the first `num_rows` are this step's, the rest kept for
    /// their buffers.
    pub rows: Vec<Row>,
    /// Rows in use.
    pub num_rows: usize,
}

impl Workspace {
    /// Buffers for a tree of `bodies` bodies and the mass matrix `mass` of its DoF whose
    /// steps need at most `max_rows` rows (three per contact point, two per joint), each
    /// touching at most every DoF: every row is there from the start, so no step allocates.
    pub(super) fn new(bodies: usize, mass: TreeMatrix, max_rows: usize) -> Self {
        let dofs = mass.len();
        Self {
            w: vec![DVec3::ZERO; bodies],
            v: vec![DVec3::ZERO; bodies],
            alpha: vec![DVec3::ZERO; bodies],
            acc: vec![DVec3::ZERO; bodies],
            composite: vec![Composite::default(); bodies],
            mass,
            f: vec![0.0; dofs],
            nu: vec![0.0; dofs],
            impulse_lt: vec![0.0; dofs],
            rows: (0..max_rows).map(|_| Row::with_capacity(dofs)).collect(),
            num_rows: 0,
        }
    }
}

/// A unilateral constraint row: `J·ν ≥ target`, impulse `λ ≥ 0`, or a friction row tied
/// to the normal before it. J touches only the columns of one body (its DoF path).
#[derive(Debug, Clone)]
pub(super) struct Row {
    /// The body whose columns (`World::cols`) J has.
    pub(super) body: usize,
    /// J on those columns, then y = L⁻ᵀ Jᵀ there (zero elsewhere).
    pub(super) y: Vec<f64>,
    /// D⁻¹ y: J M̃⁻¹ = (L⁻¹ D⁻¹ y)ᵀ, so the row's velocity change is ŷ · (L⁻ᵀ Jᵀ λ).
    pub(super) y_hat: Vec<f64>,
    /// J ν at the free velocities.
    pub(super) free: f64,
    /// 1 / (J M̃⁻¹ Jᵀ) = 1 / (y · ŷ).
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
        Row { body: 0, y: Vec::with_capacity(dofs), y_hat: Vec::with_capacity(dofs), free: 0.0, inv_diag: 0.0, target: 0.0, impulse: 0.0, kind: RowKind::FrictionY }
    }

    /// The body whose ground contact this row's normal is; `None` for limits and friction.
    pub(super) fn contact_body(&self) -> Option<usize> {
        match self.kind {
            RowKind::Unilateral { body } if body != usize::MAX => Some(body),
            _ => None,
        }
    }

    /// Makes this row's buffers hold a new row on `body`'s columns, keeping their
    /// allocations.
    pub(super) fn reset(&mut self, body: usize, target: f64, kind: RowKind) {
        self.body = body;
        self.y.clear();
        self.y_hat.clear();
        self.free = 0.0;
        self.inv_diag = 0.0;
        self.target = target;
        self.impulse = 0.0;
        self.kind = kind;
    }
}
