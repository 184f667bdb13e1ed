//! The impact runner's outputs as recorders: one per output the scene declares, each
//! owning its buffers and writing its own files. [`recorders`] builds them from the
//! scene's `outputs` (nothing undeclared is computed); the run calls
//! [`Recorder::record`] at every record time and [`Recorder::finish`] once at the end.
//!
//! Adding an output: a field in `scene::Outputs`, a recorder here, and one line in
//! [`recorders`].

use super::checkpoint::{decode, encode};
use super::damage::{damage_profile, particle_damage};
use super::fragments::{self, Fragment};
use super::scene::Scene;
use crate::dim::Vector;
use crate::engine::System;
use crate::error::{DemError, Result};
use crate::io::CsvTable;
use std::path::Path;

/// What every recorder may read besides the state: the scene, the output folder and the
/// run's geometry.
pub(super) struct Setting<'a, const D: usize> {
    /// The scene.
    pub scene: &'a Scene,
    /// The output folder.
    pub out: &'a Path,
    /// Particles of the target (the first `n_t`; the projectile's follow).
    pub n_t: usize,
    /// Particle radius R0 (m).
    pub r0: f64,
    /// Body of each particle (0 target, 1 projectile).
    pub body_of: &'a [u8],
    /// Unit impact direction (zero without a projectile).
    pub dir: Vector<D>,
    /// Projectile speed (m/s; 0 without one).
    pub speed: f64,
    /// The target's impact face and rear face (m, along `dir`).
    pub face: f64,
    /// See `face`.
    pub rear: f64,
    /// Time step (s).
    pub dt: f64,
}

/// Which pictures a record time takes (their running numbers).
#[derive(Clone, Copy, Debug)]
pub(super) struct Frame {
    /// The snapshot's number, when this record is a snapshot.
    pub snap: Option<usize>,
    /// The VTK file's number, when this record writes one.
    pub vtk: Option<usize>,
}

/// What the recorders found, for the summary.
#[derive(Default)]
pub(super) struct Findings {
    /// The fitted wave-front speed (m/s).
    pub wave_speed: Option<f64>,
    /// The fitted leading-edge velocities (foremost, 1/1000 foremost; m/s).
    pub leading_edge: (Option<f64>, Option<f64>),
    /// The fragments at the end, heaviest first.
    pub fragments: Option<Vec<Fragment>>,
}

/// One output of a run.
pub(super) trait Recorder<const D: usize> {
    /// Records the state at a record time; files written now are added to `files`.
    fn record(
        &mut self,
        _sys: &System<D>,
        _at: Frame,
        _s: &Setting<D>,
        _files: &mut Vec<String>,
    ) -> Result<()> {
        Ok(())
    }
    /// The recorder's buffers, for a checkpoint.
    fn save(&mut self) -> Vec<u8> {
        Vec::new()
    }
    /// Puts back buffers of [`Recorder::save`].
    fn load(&mut self, _bytes: &[u8]) -> std::result::Result<(), String> {
        Ok(())
    }
    /// Writes the output's files after the last step and puts what it measured into
    /// `found`.
    fn finish(
        &mut self,
        _sys: &System<D>,
        _s: &Setting<D>,
        _files: &mut Vec<String>,
        _found: &mut Findings,
    ) -> Result<()> {
        Ok(())
    }
}

/// The recorders of the outputs `s.scene` declares, in the order their files are listed
/// in the summary. Outputs along the impact direction need a projectile.
pub(super) fn recorders<const D: usize>(s: &Setting<D>) -> Result<Vec<Box<dyn Recorder<D>>>> {
    let o = &s.scene.outputs;
    let impact = s.scene.projectile.is_some();
    let mut r: Vec<Box<dyn Recorder<D>>> = Vec::new();
    if o.damage_profile && impact {
        r.push(Box::new(Profile {
            csv: CsvTable::new(&["time_s", "distance_m", "bonds", "broken_fraction"]),
            curves: Vec::new(),
        }));
    }
    if o.damage_history {
        r.push(Box::new(Damage {
            csv: CsvTable::new(&["time_s", "broken_fraction"]),
            pts: Vec::new(),
        }));
    }
    if o.wave_front && impact {
        r.push(Box::new(Front {
            csv: CsvTable::new(&["time_s", "front_m"]),
            pts: Vec::new(),
        }));
    }
    if o.leading_edge && impact {
        r.push(Box::new(Edge {
            csv: CsvTable::new(&["time_s", "edge_m", "edge_p999_m"]),
            pts: Vec::new(),
            scratch: Vec::new(),
        }));
    }
    if o.fragments {
        r.push(Box::new(Fragments));
    }
    if o.vtk_every_s.is_some() {
        r.push(Box::new(Vtk::new(s.out)?));
    }
    if o.snapshots_every_s.is_some() {
        r.push(Box::new(Snapshots {
            csv: CsvTable::new(&["index", "time_s", "speed_scale_m_s", "broken_fraction"]),
        }));
    }
    if o.energy_ledger {
        r.push(Box::new(Energy {
            csv: CsvTable::new(&[
                "time_s",
                "kinetic_j",
                "spring_j",
                "repulsion_j",
                "dissipated_j",
                "total_j",
            ]),
        }));
    }
    Ok(r)
}

impl<const D: usize> Setting<'_, D> {
    /// The target's depth along the impact direction (m).
    fn depth(&self) -> f64 {
        self.rear - self.face
    }

    /// Writes `table` to `name` in the output folder and lists the file.
    fn save(&self, table: &mut CsvTable, name: &str, files: &mut Vec<String>) -> Result<()> {
        let p = self.out.join(name);
        table.write(&p)?;
        push(files, &p);
        Ok(())
    }
}

fn push(files: &mut Vec<String>, p: &Path) {
    files.push(p.display().to_string());
}

/// `damage_profile.csv` and `.svg`: the target's broken fraction by depth at every
/// snapshot (or at the end).
struct Profile {
    csv: CsvTable,
    curves: Vec<(String, Vec<(f64, f64)>)>,
}

impl<const D: usize> Recorder<D> for Profile {
    fn save(&mut self) -> Vec<u8> {
        encode(&(self.csv.bytes(), &self.curves))
    }

    fn load(&mut self, b: &[u8]) -> std::result::Result<(), String> {
        let (csv, curves) = decode(b)?;
        (self.csv, self.curves) = (CsvTable::from_bytes(csv), curves);
        Ok(())
    }

    fn record(
        &mut self,
        sys: &System<D>,
        at: Frame,
        s: &Setting<D>,
        _: &mut Vec<String>,
    ) -> Result<()> {
        let end = s.scene.duration_s - 0.5 * s.dt;
        if sys.time > 0.0 && (at.snap.is_some() || sys.time >= end) {
            let slabs = damage_profile(&sys.network, &sys.x, s.n_t, &s.dir, s.face, s.depth());
            let mut pts = Vec::with_capacity(slabs.len());
            for (k, (bonds, frac)) in slabs.iter().enumerate() {
                let d = (k as f64 + 0.5) * s.depth() / slabs.len() as f64;
                self.csv.row(&[&sys.time, &d, bonds, frac]);
                if *bonds > 0 {
                    pts.push((d * 1e3, frac * 100.0));
                }
            }
            self.curves
                .push((format!("t = {:.2} μs", sys.time * 1e6), pts));
        }
        Ok(())
    }

    fn finish(
        &mut self,
        _: &System<D>,
        s: &Setting<D>,
        files: &mut Vec<String>,
        _: &mut Findings,
    ) -> Result<()> {
        s.save(&mut self.csv, "damage_profile.csv", files)?;
        let p = s.out.join("damage_profile.svg");
        crate::plot::xy_svg(
            &p,
            &format!(
                "{}: broken bonds against distance from the impact face",
                s.scene.name
            ),
            "distance from the impact face (mm)",
            "broken bonds (%)",
            &self.curves,
        )?;
        push(files, &p);
        Ok(())
    }
}

/// `damage.csv` and `damage.svg`: the broken-bond fraction over time.
struct Damage {
    csv: CsvTable,
    pts: Vec<(f64, f64)>,
}

impl<const D: usize> Recorder<D> for Damage {
    fn save(&mut self) -> Vec<u8> {
        encode(&(self.csv.bytes(), &self.pts))
    }

    fn load(&mut self, b: &[u8]) -> std::result::Result<(), String> {
        let (csv, pts) = decode(b)?;
        (self.csv, self.pts) = (CsvTable::from_bytes(csv), pts);
        Ok(())
    }

    fn record(
        &mut self,
        sys: &System<D>,
        _: Frame,
        _: &Setting<D>,
        _: &mut Vec<String>,
    ) -> Result<()> {
        let bf = sys.network.broken_fraction();
        self.csv.row(&[&sys.time, &bf]);
        self.pts.push((sys.time * 1e6, bf * 100.0));
        Ok(())
    }

    fn finish(
        &mut self,
        _: &System<D>,
        s: &Setting<D>,
        files: &mut Vec<String>,
        _: &mut Findings,
    ) -> Result<()> {
        s.save(&mut self.csv, "damage.csv", files)?;
        let p = s.out.join("damage.svg");
        crate::plot::xy_svg(
            &p,
            &format!("{}: broken bonds", s.scene.name),
            "time (μs)",
            "broken bonds (%)",
            &[("broken-bond fraction".to_string(), self.pts.clone())],
        )?;
        push(files, &p);
        Ok(())
    }
}

/// `wave_front.csv`: the furthest target particle faster than 1 % of the projectile's
/// speed, and the fitted front speed.
struct Front {
    csv: CsvTable,
    pts: Vec<(f64, f64)>,
}

impl<const D: usize> Recorder<D> for Front {
    fn save(&mut self) -> Vec<u8> {
        encode(&(self.csv.bytes(), &self.pts))
    }

    fn load(&mut self, b: &[u8]) -> std::result::Result<(), String> {
        let (csv, pts) = decode(b)?;
        (self.csv, self.pts) = (CsvTable::from_bytes(csv), pts);
        Ok(())
    }

    fn record(
        &mut self,
        sys: &System<D>,
        _: Frame,
        s: &Setting<D>,
        _: &mut Vec<String>,
    ) -> Result<()> {
        let v_threshold = 0.01 * s.speed;
        let f = (0..s.n_t)
            .filter(|&i| sys.v[i].norm() > v_threshold)
            .map(|i| sys.x[i].dot(&s.dir) - s.face)
            .fold(0.0, f64::max);
        self.csv.row(&[&sys.time, &f]);
        self.pts.push((sys.time, f));
        Ok(())
    }

    fn finish(
        &mut self,
        _: &System<D>,
        s: &Setting<D>,
        files: &mut Vec<String>,
        found: &mut Findings,
    ) -> Result<()> {
        s.save(&mut self.csv, "wave_front.csv", files)?;
        // Least squares over the records where the front is between 10 % and 80 % of
        // the target's depth (after the first contact, before the far face).
        let pts: Vec<(f64, f64)> = self
            .pts
            .iter()
            .copied()
            .filter(|&(_, f)| f > 0.1 * s.depth() && f < 0.8 * s.depth())
            .collect();
        found.wave_speed = least_squares_slope(&pts);
        Ok(())
    }
}

/// `leading_edge.csv`: how far the foremost particle (and the 1/1000 foremost) is past
/// the target's rear face, and the fitted velocities.
struct Edge {
    csv: CsvTable,
    pts: Vec<(f64, f64, f64)>,
    scratch: Vec<f64>,
}

impl<const D: usize> Recorder<D> for Edge {
    fn save(&mut self) -> Vec<u8> {
        encode(&(self.csv.bytes(), &self.pts))
    }

    fn load(&mut self, b: &[u8]) -> std::result::Result<(), String> {
        let (csv, pts) = decode(b)?;
        (self.csv, self.pts) = (CsvTable::from_bytes(csv), pts);
        Ok(())
    }

    fn record(
        &mut self,
        sys: &System<D>,
        _: Frame,
        s: &Setting<D>,
        _: &mut Vec<String>,
    ) -> Result<()> {
        self.scratch.clear();
        self.scratch
            .extend(sys.x.iter().map(|p| p.dot(&s.dir) - s.rear));
        let e = self
            .scratch
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        // The 1/1000 foremost: a front that a few stray particles do not set.
        let k = (self.scratch.len() / 1000).max(1) - 1;
        let (_, q, _) = self
            .scratch
            .select_nth_unstable_by(k, |a, b| b.total_cmp(a));
        let q = *q;
        self.csv.row(&[&sys.time, &e, &q]);
        self.pts.push((sys.time, e, q));
        Ok(())
    }

    fn finish(
        &mut self,
        _: &System<D>,
        s: &Setting<D>,
        files: &mut Vec<String>,
        found: &mut Findings,
    ) -> Result<()> {
        s.save(&mut self.csv, "leading_edge.csv", files)?;
        // Least squares over the second half of the records in which the edge is past
        // the rear face (the cloud has formed).
        let fit = |col: usize| {
            let past: Vec<(f64, f64)> = self
                .pts
                .iter()
                .map(|p| (p.0, if col == 1 { p.1 } else { p.2 }))
                .filter(|&(_, e)| e > 0.0)
                .collect();
            least_squares_slope(&past[past.len() / 2..])
        };
        found.leading_edge = (fit(1), fit(2));
        Ok(())
    }
}

/// `fragments.csv`, `fragments.svg`, `fragments-velocity.svg`: the connected components
/// of intact bonds at the end.
struct Fragments;

impl<const D: usize> Recorder<D> for Fragments {
    fn finish(
        &mut self,
        sys: &System<D>,
        s: &Setting<D>,
        files: &mut Vec<String>,
        found: &mut Findings,
    ) -> Result<()> {
        let fr = fragments::fragments(&sys.network, &sys.x, &sys.v, &sys.mass, s.body_of);
        s.save(&mut fragments::csv::<D>(&fr), "fragments.csv", files)?;
        let p = s.out.join("fragments.svg");
        fragments::svg(&p, &s.scene.name, &fr, s.dir.as_slice())?;
        push(files, &p);
        found.fragments = Some(fr);
        Ok(())
    }
}

/// `vtk/particles_<k>.vtk` for ParaView.
struct Vtk;

impl Vtk {
    fn new(out: &Path) -> Result<Self> {
        let dir = out.join("vtk");
        std::fs::create_dir_all(&dir).map_err(|e| DemError::Io {
            path: dir.display().to_string(),
            error: e,
        })?;
        Ok(Vtk)
    }
}

impl<const D: usize> Recorder<D> for Vtk {
    fn record(
        &mut self,
        sys: &System<D>,
        at: Frame,
        s: &Setting<D>,
        files: &mut Vec<String>,
    ) -> Result<()> {
        if let Some(idx) = at.vtk {
            let dmg = particle_damage(&sys.network, sys.len());
            let lab = s
                .scene
                .outputs
                .fragments
                .then(|| fragments::labels(&sys.network, sys.len()));
            let p = s.out.join("vtk").join(format!("particles_{idx:03}.vtk"));
            super::vtk::write(
                &p,
                &format!("{} t = {:.6e} s", s.scene.name, sys.time),
                &sys.x,
                &sys.v,
                s.r0,
                s.body_of,
                &dmg,
                lab.as_deref(),
            )?;
            push(files, &p);
        }
        Ok(())
    }
}

/// Snapshots (2D: speed and damage, SVG up to [`super::SVG_SNAPSHOT_LIMIT`] particles,
/// PNG above; 3D: a side view of the bodies) and `snapshots.csv`.
struct Snapshots {
    csv: CsvTable,
}

impl<const D: usize> Recorder<D> for Snapshots {
    fn save(&mut self) -> Vec<u8> {
        encode(&self.csv.bytes())
    }

    fn load(&mut self, b: &[u8]) -> std::result::Result<(), String> {
        self.csv = CsvTable::from_bytes(decode(b)?);
        Ok(())
    }

    fn record(
        &mut self,
        sys: &System<D>,
        at: Frame,
        s: &Setting<D>,
        files: &mut Vec<String>,
    ) -> Result<()> {
        let Some(idx) = at.snap else {
            return Ok(());
        };
        let (name, out, r0) = (&s.scene.name, s.out, s.r0);
        if D == 3 {
            let p = out.join(format!("snapshot-{idx:03}-bodies.png"));
            let view = crate::plot::side_view(s.dir.as_slice());
            crate::plot::bodies_png(&p, &sys.x, r0, s.body_of, view, 1000)?;
            push(files, &p);
            self.csv
                .row(&[&idx, &sys.time, &"", &sys.network.broken_fraction()]);
            return Ok(());
        }
        let speed: Vec<f64> = sys.v.iter().map(|v| v.norm()).collect();
        // The target's speeds set the scale (the projectile would swamp it), at their
        // 99.5th percentile, so that a few ejected particles do not wash out the wave.
        let vmax = {
            let mut v: Vec<f64> = speed[..s.n_t].to_vec();
            v.sort_by(f64::total_cmp);
            v[((v.len() - 1) as f64 * 0.995) as usize]
        };
        let dmg = particle_damage(&sys.network, sys.len());
        let t_us = sys.time * 1e6;
        if sys.len() <= super::SVG_SNAPSHOT_LIMIT {
            let p = out.join(format!("snapshot-{idx:03}-speed.svg"));
            crate::plot::field_svg(
                &p,
                &format!("{name}: t = {t_us:.2} μs, speed"),
                &sys.x,
                r0,
                &speed,
                vmax,
                "speed (m/s)",
            )?;
            push(files, &p);
            let p = out.join(format!("snapshot-{idx:03}-damage.svg"));
            crate::plot::field_svg(
                &p,
                &format!("{name}: t = {t_us:.2} μs, broken bonds per particle"),
                &sys.x,
                r0,
                &dmg,
                1.0,
                "broken fraction",
            )?;
            push(files, &p);
        } else {
            for (kind, vals, top) in [("speed", &speed, vmax), ("damage", &dmg, 1.0)] {
                let p = out.join(format!("snapshot-{idx:03}-{kind}.png"));
                crate::plot::field_png(&p, &sys.x, r0, vals, top, 1000)?;
                push(files, &p);
            }
        }
        self.csv
            .row(&[&idx, &sys.time, &vmax, &sys.network.broken_fraction()]);
        Ok(())
    }

    fn finish(
        &mut self,
        _: &System<D>,
        s: &Setting<D>,
        files: &mut Vec<String>,
        _: &mut Findings,
    ) -> Result<()> {
        s.save(&mut self.csv, "snapshots.csv", files)?;
        Ok(())
    }
}

/// `energy.csv`: the ledger's terms over time (the run computes energies at every record
/// time when this output is declared).
struct Energy {
    csv: CsvTable,
}

impl<const D: usize> Recorder<D> for Energy {
    fn save(&mut self) -> Vec<u8> {
        encode(&self.csv.bytes())
    }

    fn load(&mut self, b: &[u8]) -> std::result::Result<(), String> {
        self.csv = CsvTable::from_bytes(decode(b)?);
        Ok(())
    }

    fn record(
        &mut self,
        sys: &System<D>,
        _: Frame,
        _: &Setting<D>,
        _: &mut Vec<String>,
    ) -> Result<()> {
        let l = sys.ledger;
        self.csv.row(&[
            &sys.time,
            &l.kinetic,
            &l.spring,
            &l.repulsion,
            &l.dissipated,
            &l.total(),
        ]);
        Ok(())
    }

    fn finish(
        &mut self,
        _: &System<D>,
        s: &Setting<D>,
        files: &mut Vec<String>,
        _: &mut Findings,
    ) -> Result<()> {
        s.save(&mut self.csv, "energy.csv", files)?;
        Ok(())
    }
}

/// Slope of the least-squares line through (t, y) points; None for fewer than 3.
fn least_squares_slope(pts: &[(f64, f64)]) -> Option<f64> {
    if pts.len() < 3 {
        return None;
    }
    let n = pts.len() as f64;
    let (mt, mf) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let cov: f64 = pts.iter().map(|p| (p.0 - mt) * (p.1 - mf)).sum();
    let var: f64 = pts.iter().map(|p| (p.0 - mt).powi(2)).sum();
    (var > 0.0).then(|| cov / var)
}
