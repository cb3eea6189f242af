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
    /// This step's contacts, one per point near the ground.
    pub contacts: Pool<Contact>,
    /// This step's friction patches (`TreeFriction::Patch`), one per run of `contacts`.
    pub patches: Pool<Contact>,
    /// This step's joint-limit rows.
    pub limits: Pool<Limit>,
    /// Runs of contacts on one body, as (first, past the last).
    pub runs: Vec<(usize, usize)>,
    /// Runs of limits on one body.
    pub limit_runs: Vec<(usize, usize)>,
    /// One run's columns of `impulse_lt`, gathered.
    pub local: Vec<f64>,
}

impl Workspace {
    /// Buffers for a tree of `bodies` bodies and the mass matrix `mass` of its DoF whose
    /// steps need at most `max_contacts` contacts (one per point) and `max_limits` limit
    /// rows (two per joint), each touching at most every DoF: all are there from the
    /// start, so no step allocates.
    pub(super) fn new(bodies: usize, mass: TreeMatrix, max_contacts: usize, max_limits: usize) -> Self {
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
            contacts: Pool::new(max_contacts, || Contact::with_capacity(dofs)),
            patches: Pool::new(bodies, || Contact::with_capacity(dofs)),
            limits: Pool::new(max_limits, || Limit::with_capacity(dofs)),
            runs: Vec::with_capacity(max_contacts),
            limit_runs: Vec::with_capacity(max_limits),
            local: Vec::with_capacity(dofs),
        }
    }
}

/// Items kept between steps for their buffers; the first `len` are this step's.
#[derive(Debug, Clone)]
pub(super) struct Pool<T> {
    items: Vec<T>,
    len: usize,
}

// By hand: the derive would ask `T: Default`, and an empty pool needs no item.
impl<T> Default for Pool<T> {
    fn default() -> Self {
        Pool { items: Vec::new(), len: 0 }
    }
}

impl<T> Pool<T> {
    /// `n` items made by `make`.
    fn new(n: usize, make: impl Fn() -> T) -> Self {
        Pool { items: (0..n).map(|_| make()).collect(), len: 0 }
    }

    /// Forgets this step's items, keeping their buffers.
    pub(super) fn clear(&mut self) {
        self.len = 0;
    }

    /// This step's items.
    pub(super) fn as_slice(&self) -> &[T] {
        &self.items[..self.len]
    }

    /// This step's items, mutable.
    pub(super) fn as_mut_slice(&mut self) -> &mut [T] {
        &mut self.items[..self.len]
    }

    /// This step's items, mutable, one by one.
    pub(super) fn iter_mut(&mut self) -> std::slice::IterMut<'_, T> {
        self.as_mut_slice().iter_mut()
    }

    /// The next kept item, or a new one made by `make` (the pool holds as many as a
    /// step can need, so making one is only a safeguard).
    fn slot(&mut self, make: impl FnOnce() -> T) -> &mut T {
        if self.len == self.items.len() {
            self.items.push(make());
        }
        self.len += 1;
        &mut self.items[self.len - 1]
    }
}

/// A contact point: a unilateral normal row (z) and two friction rows (x, y) in a
/// circular cone, all on one body's columns (`World::cols`, its DoF path). A friction
/// patch is one too: its x and y rows are the force at the centre of the body's points,
/// its z row the twist about the vertical, bounded together by the points' normals.
#[derive(Debug, Clone)]
pub(super) struct Contact {
    /// The body whose point it is.
    pub(super) body: usize,
    /// The point's index among all the world's points (`World::warm`); a patch's body.
    pub(super) point: usize,
    /// Where the row acts (world): the point, or the patch's centre.
    pub(super) at: DVec3,
    /// A patch's twist lever (m); 0 for a point.
    pub(super) lever: f64,
    /// A point whose friction its body's patch carries (its own cone is then empty).
    pub(super) in_patch: bool,
    /// J's three rows per column (the point's velocity per unit rate), then
    /// y = L⁻ᵀ Jᵀ there (zero elsewhere).
    pub(super) y: Vec<DVec3>,
    /// D⁻¹ y: J M̃⁻¹ = (L⁻¹ D⁻¹ y)ᵀ, so a row's velocity change is ŷ · (L⁻ᵀ Jᵀ λ).
    pub(super) y_hat: Vec<DVec3>,
    /// J ν at the free velocities.
    pub(super) free: DVec3,
    /// 1 / (J M̃⁻¹ Jᵀ) of each row, = 1 / (y · ŷ).
    pub(super) inv_diag: DVec3,
    /// A patch's whole (J M̃⁻¹ Jᵀ)⁻¹, its force and twist rows together (the force at a
    /// point off the body's centre of mass turns it, so the rows are coupled); zero for a
    /// point, whose rows go one by one.
    pub(super) inv_block: DMat3,
    /// The least normal velocity.
    pub(super) target: f64,
    /// Friction coefficient.
    pub(super) mu: f64,
    /// The impulse the solver has applied (N·s), friction x and y, normal z.
    pub(super) impulse: DVec3,
}

impl Contact {
    fn with_capacity(dofs: usize) -> Self {
        Contact { body: 0, point: 0, at: DVec3::ZERO, lever: 0.0, in_patch: false, y: Vec::with_capacity(dofs), y_hat: Vec::with_capacity(dofs), free: DVec3::ZERO, inv_diag: DVec3::ZERO, inv_block: DMat3::ZERO, target: 0.0, mu: 0.0, impulse: DVec3::ZERO }
    }
}

impl Pool<Contact> {
    /// A new contact at `point` of `body` starting from `impulse`, its buffers empty.
    pub(super) fn next(&mut self, body: usize, point: usize, target: f64, mu: f64, impulse: DVec3) -> &mut Contact {
        let c = self.slot(|| Contact::with_capacity(0));
        c.body = body;
        c.point = point;
        c.at = DVec3::ZERO;
        c.lever = 0.0;
        c.in_patch = false;
        c.y.clear();
        c.y_hat.clear();
        c.inv_block = DMat3::ZERO;
        c.target = target;
        c.mu = mu;
        c.impulse = impulse;
        c
    }
}

/// A joint-limit row: `J·ν ≥ target`, impulse `λ ≥ 0`, on the joint body's columns.
#[derive(Debug, Clone)]
pub(super) struct Limit {
    /// The body whose joint it is.
    pub(super) body: usize,
    /// Its index among the world's limits: 2 × DoF, + 1 for the upper one.
    pub(super) slot: usize,
    /// J on those columns, then y = L⁻ᵀ Jᵀ.
    pub(super) y: Vec<f64>,
    /// D⁻¹ y.
    pub(super) y_hat: Vec<f64>,
    /// J ν at the free velocities.
    pub(super) free: f64,
    /// 1 / (y · ŷ).
    pub(super) inv_diag: f64,
    /// The least velocity along the row.
    pub(super) target: f64,
    /// The impulse the solver has applied (N·m·s).
    pub(super) impulse: f64,
}

impl Limit {
    fn with_capacity(dofs: usize) -> Self {
        Limit { body: 0, slot: 0, y: Vec::with_capacity(dofs), y_hat: Vec::with_capacity(dofs), free: 0.0, inv_diag: 0.0, target: 0.0, impulse: 0.0 }
    }
}

impl Pool<Limit> {
    /// A new limit row `slot` on `body` starting from `impulse`, its buffers empty.
    pub(super) fn next(&mut self, body: usize, slot: usize, target: f64, impulse: f64) -> &mut Limit {
        let r = self.slot(|| Limit::with_capacity(0));
        r.body = body;
        r.slot = slot;
        r.y.clear();
        r.y_hat.clear();
        r.target = target;
        r.impulse = impulse;
        r
    }
}
