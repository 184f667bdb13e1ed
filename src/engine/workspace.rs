//! The force kernel's scratch buffers: per-bond and per-angle forces between the kernel's
//! two stages, the per-particle failure counts the break pass reads, and the per-chunk
//! partial sums. They are derived from the state at every evaluation and only grow, so a
//! time step allocates nothing.

/// Scratch of one [`super::System`].
#[derive(Clone, Debug, Default)]
pub(crate) struct Workspace {
    /// End forces of every angle from the last evaluation (N): 2·D values per angle.
    pub(crate) angle_force: Vec<f64>,
    /// Force on the first particle of each bond from the last evaluation (N), one array
    /// per axis (axis c at `c·stride ..`, stride = bonds + padding).
    pub(crate) bond_force: Vec<f64>,
    /// Per particle: its bonds (as first particle) that met a failure criterion.
    pub(crate) n_fail: Vec<u32>,
    /// Per chunk: the spring and repulsion energies of its bonds (J).
    pub(crate) partials: Vec<[f64; 2]>,
    /// Per chunk: its contact energy (J).
    pub(crate) partials2: Vec<f64>,
    /// Per chunk: the power F·v and the largest force on a mobile particle of the last
    /// evaluation, when FIRE asked for them.
    pub(crate) fire_partials: Vec<[f64; 2]>,
}

impl Workspace {
    /// Scratch for `n` particles and `angle_values` angle end-force values; the per-bond
    /// and per-chunk buffers grow at the first evaluation.
    pub(crate) fn new(n: usize, angle_values: usize) -> Self {
        Workspace {
            angle_force: vec![0.0; angle_values],
            n_fail: vec![0; n],
            ..Workspace::default()
        }
    }
}
