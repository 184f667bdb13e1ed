//! Everything that depends on the spatial dimension D lives here, so that the rest of the
//! code is written once for `SVector<f64, D>` with `D = 2` (discs) or `D = 3` (spheres).

use nalgebra::SVector;

/// A position, velocity or force vector in D dimensions (SI units: m, m/s, N).
pub type Vector<const D: usize> = SVector<f64, D>;

/// Volume of one particle of radius `r0` (m): πR0² (2D, an area) or 4/3·πR0³ (3D).
/// This is the volume that defines the packing fraction Θ.
pub fn particle_measure<const D: usize>(r0: f64) -> f64 {
    match D {
        2 => std::f64::consts::PI * r0 * r0,
        3 => 4.0 / 3.0 * std::f64::consts::PI * r0 * r0 * r0,
        _ => panic!("dimension {D} is not supported (2 or 3)"),
    }
}

/// Radius R0 (m) that gives packing fraction `theta` for `n` particles in a region of
/// measure `measure` (m² in 2D, m³ in 3D): Θ = N·v(R0)/V.
pub fn radius_for_theta<const D: usize>(n: usize, theta: f64, measure: f64) -> f64 {
    let unit = particle_measure::<D>(1.0);
    (theta * measure / (n as f64 * unit)).powf(1.0 / D as f64)
}

/// [`radius_for_theta`] for a dimension known at run time (2 or 3).
pub fn radius_for_theta_dyn(dim: usize, n: usize, theta: f64, measure: f64) -> f64 {
    if dim == 2 {
        radius_for_theta::<2>(n, theta, measure)
    } else {
        radius_for_theta::<3>(n, theta, measure)
    }
}

/// Out-of-plane thickness (m) that turns a D-dimensional measure into a volume: 2D discs
/// are cylinders of height 2R0, so a 2D area A has volume A·2R0; in 3D it is 1.
pub fn thickness<const D: usize>(r0: f64) -> f64 {
    if D == 2 { 2.0 * r0 } else { 1.0 }
}

/// Volume (m³) of a region of D-dimensional measure `measure`, with the 2D thickness rule.
pub fn volume<const D: usize>(measure: f64, r0: f64) -> f64 {
    measure * thickness::<D>(r0)
}

/// Rigidity threshold of a central-force network: mean coordination 2·D (Maxwell counting).
pub fn rigidity_threshold<const D: usize>() -> f64 {
    2.0 * D as f64
}

/// Random sequential addition (RSA) jamming coverage of hard D-spheres: 0.547 (2D), 0.384
/// (3D). The `random` protocol cannot place more than this fraction of exclusion spheres.
pub fn rsa_jamming_limit<const D: usize>() -> f64 {
    if D == 2 { 0.547 } else { 0.384 }
}

/// A rotation of the D-space by the angles `angles` (rad): one angle in 2D, Euler angles
/// z-y-x in 3D. Used by tests of rotational invariance.
pub fn rotation<const D: usize>(angles: [f64; 3]) -> nalgebra::SMatrix<f64, D, D> {
    let mut m = nalgebra::SMatrix::<f64, D, D>::identity();
    match D {
        2 => {
            let (s, c) = angles[0].sin_cos();
            m[(0, 0)] = c;
            m[(0, 1)] = -s;
            m[(1, 0)] = s;
            m[(1, 1)] = c;
        }
        3 => {
            let r = nalgebra::Rotation3::from_euler_angles(angles[2], angles[1], angles[0]);
            for a in 0..3 {
                for b in 0..3 {
                    m[(a, b)] = r[(a, b)];
                }
            }
        }
        _ => panic!("dimension {D} is not supported (2 or 3)"),
    }
    m
}

/// The components of a slice of vectors as one flat slice of `D·n` values (x₀, y₀, x₁,
/// y₁, …), for the SIMD passes that load a particle's components at once.
pub fn flat<const D: usize>(v: &[Vector<D>]) -> &[f64] {
    const { assert!(std::mem::size_of::<Vector<D>>() == D * std::mem::size_of::<f64>()) };
    // SAFETY: `SVector<f64, D>` is a `repr(C)` matrix over a `repr(transparent)` array
    // storage `[[f64; D]; 1]`: exactly D contiguous f64 without padding (size asserted
    // above), so n of them are D·n contiguous f64, aligned as f64.
    unsafe { std::slice::from_raw_parts(v.as_ptr().cast::<f64>(), D * v.len()) }
}

/// [`flat`] for a mutable slice.
pub fn flat_mut<const D: usize>(v: &mut [Vector<D>]) -> &mut [f64] {
    const { assert!(std::mem::size_of::<Vector<D>>() == D * std::mem::size_of::<f64>()) };
    // SAFETY: as in `flat`; the borrow is unique for its lifetime.
    unsafe { std::slice::from_raw_parts_mut(v.as_mut_ptr().cast::<f64>(), D * v.len()) }
}

/// Calls a function that is generic over the dimension with `D` = `dim`:
/// `by_dim!(dim, curve::run(&opt))` is `curve::run::<2>(&opt)` for 2 and
/// `curve::run::<3>(&opt)` for 3; any other `dim` is an error naming `dim` (the
/// function's error type must come from [`DemError`](crate::DemError)).
#[macro_export]
macro_rules! by_dim {
    ($dim:expr, $($f:ident)::+ ($($arg:expr),* $(,)?)) => {
        match $dim {
            2 => $($f)::+::<2>($($arg),*),
            3 => $($f)::+::<3>($($arg),*),
            d => Err($crate::DemError::invalid("dim", d, "2 or 3").into()),
        }
    };
}
