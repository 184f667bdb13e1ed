//! VTK output for ParaView: legacy binary polydata (`.vtk`), one file per snapshot, named
//! `particles_<k>.vtk` so that ParaView opens the series as one time-dependent data set.
//! Points are the particle centres (z = 0 in 2D) as vertices; point data are the
//! velocity (m/s), speed (m/s), radius (m; for the Glyph filter's scale), body (0 target,
//! 1 impactor), damage (broken fraction of the particle's initial bonds) and, where the
//! scene asks for fragments, the fragment label.

use crate::dim::Vector;
use crate::error::Result;
use crate::io::write_atomic;
use std::path::Path;

fn put_f32(buf: &mut Vec<u8>, v: f64) {
    buf.extend_from_slice(&(v as f32).to_be_bytes());
}

/// Writes one snapshot (atomically): positions `x` (m), velocities `v` (m/s), radius
/// `r0` (m), body and damage per particle, and fragment labels if given.
#[allow(clippy::too_many_arguments)]
pub fn write<const D: usize>(
    path: &Path,
    title: &str,
    x: &[Vector<D>],
    v: &[Vector<D>],
    r0: f64,
    body: &[u8],
    damage: &[f64],
    fragment: Option<&[u32]>,
) -> Result<()> {
    let n = x.len();
    let mut b: Vec<u8> = Vec::with_capacity(n * 48 + 1024);
    let title: String = title.chars().filter(|c| *c != '\n').take(200).collect();
    b.extend_from_slice(
        format!(
            "# vtk DataFile Version 3.0\n{title}\nBINARY\nDATASET POLYDATA\nPOINTS {n} float\n"
        )
        .as_bytes(),
    );
    for p in x {
        for k in 0..3 {
            put_f32(&mut b, if k < D { p[k] } else { 0.0 });
        }
    }
    b.extend_from_slice(format!("\nVERTICES {n} {}\n", 2 * n).as_bytes());
    for i in 0..n {
        b.extend_from_slice(&1i32.to_be_bytes());
        b.extend_from_slice(&(i as i32).to_be_bytes());
    }
    b.extend_from_slice(format!("\nPOINT_DATA {n}\nVECTORS velocity float\n").as_bytes());
    for q in v {
        for k in 0..3 {
            put_f32(&mut b, if k < D { q[k] } else { 0.0 });
        }
    }
    let mut scalars = |name: &str, ty: &str, vals: &mut dyn Iterator<Item = Vec<u8>>| {
        b.extend_from_slice(format!("\nSCALARS {name} {ty} 1\nLOOKUP_TABLE default\n").as_bytes());
        for bytes in vals {
            b.extend_from_slice(&bytes);
        }
    };
    scalars(
        "speed",
        "float",
        &mut v.iter().map(|q| (q.norm() as f32).to_be_bytes().to_vec()),
    );
    scalars(
        "radius",
        "float",
        &mut (0..n).map(|_| (r0 as f32).to_be_bytes().to_vec()),
    );
    scalars(
        "body",
        "int",
        &mut body.iter().map(|&c| (c as i32).to_be_bytes().to_vec()),
    );
    scalars(
        "damage",
        "float",
        &mut damage.iter().map(|&d| (d as f32).to_be_bytes().to_vec()),
    );
    if let Some(f) = fragment {
        scalars(
            "fragment",
            "int",
            &mut f.iter().map(|&l| (l as i32).to_be_bytes().to_vec()),
        );
    }
    b.push(b'\n');
    write_atomic(path, &b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_and_sizes() {
        let dir = std::env::temp_dir().join(format!("dem-fit-vtk-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.vtk");
        let x = vec![
            Vector::<3>::new(1.0, 2.0, 3.0),
            Vector::<3>::new(4.0, 5.0, 6.0),
        ];
        let v = vec![Vector::<3>::new(0.0, 0.0, -3.0), Vector::<3>::zeros()];
        write(&p, "t", &x, &v, 0.5, &[0, 1], &[0.0, 0.25], Some(&[0, 1])).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        let text = String::from_utf8_lossy(&bytes);
        assert!(text.starts_with(
            "# vtk DataFile Version 3.0\nt\nBINARY\nDATASET POLYDATA\nPOINTS 2 float\n"
        ));
        for key in [
            "VERTICES 2 4",
            "POINT_DATA 2",
            "VECTORS velocity float",
            "SCALARS body int 1",
            "SCALARS fragment int 1",
        ] {
            assert!(text.contains(key), "{key}");
        }
        // The first point's coordinates follow the POINTS line as big-endian f32.
        let start = text.find("POINTS 2 float\n").unwrap() + "POINTS 2 float\n".len();
        let z = f32::from_be_bytes(bytes[start + 8..start + 12].try_into().unwrap());
        assert_eq!(z, 3.0);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
