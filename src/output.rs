//! Parallel HDF5 snapshots written collectively by all ranks, in global-id order (so files from
//! different rank counts compare equal), with an XDMF index for ParaView. Field by field, each
//! rank sends its particles' values to the rank that holds their block of global ids, and every
//! rank writes its contiguous block with one collective H5Dwrite per dataset; one field at a
//! time keeps the memory this takes to a few words per particle.

use crate::domain::Ranks;
use crate::math::DIM;
use crate::particles::{Field, Particles};
use crate::restart::{self, RunState};
use crate::solver::SolverState;
use anyhow::{ensure, Context, Result};
use hdf5::types::VarLenUnicode;
use hdf5_sys::{h5, h5d, h5p, h5s, h5t};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Writes `snap_NNNNNN.h5` files and `snapshots.xmf` into one folder, and rotating
/// `checkpoint_SSSSSSSSSS.h5` files (named by step). Both hold every field present and the run
/// state, so either is a restart point (`restart`).
pub struct SnapshotWriter {
    dir: PathBuf,
    total: u64,
    case_text: String,
    written: Vec<(String, u64, f64)>,
    fields: Vec<(Field, usize)>,
    /// Wall time of the invocations before this one (s), and the start of this one.
    wall_before: f64,
    clock: Instant,
}

impl SnapshotWriter {
    /// A writer for `total` particles with the fields of `p`; `case_text` goes into every file
    /// as an attribute; `written` lists the snapshots already written and `wall_before` the wall
    /// time spent (by the run a restart continues).
    pub fn new(
        dir: &Path,
        total: u64,
        case_text: String,
        p: &Particles,
        written: Vec<(String, u64, f64)>,
        wall_before: f64,
    ) -> Self {
        let fields =
            p.fields().into_iter().filter_map(|f| p.column(f).map(|c| (f, c.width()))).collect();
        Self {
            dir: dir.to_path_buf(),
            total,
            case_text,
            written,
            fields,
            wall_before,
            clock: Instant::now(),
        }
    }

    /// Wall time of the run so far, over every invocation (s; the slowest rank's, the same on
    /// every rank). Collective.
    pub fn wall_seconds(&self, ranks: &Ranks) -> f64 {
        ranks.max_f64(self.wall_before + self.clock.elapsed().as_secs_f64())
    }

    /// Write the next snapshot collectively (every rank must call this); `next_output` is the
    /// time of the one after it.
    pub fn snapshot(
        &mut self,
        ranks: &Ranks,
        p: &Particles,
        solver: SolverState,
        next_output: f64,
    ) -> Result<PathBuf> {
        self.write_snapshot(ranks, p, solver, next_output, false)
    }

    /// Write the final snapshot of a run a guard stopped, as `snapshot`, marked so that no run
    /// continues from it (`RunState::stopped_by_guard`).
    pub fn guard_snapshot(
        &mut self,
        ranks: &Ranks,
        p: &Particles,
        solver: SolverState,
        next_output: f64,
    ) -> Result<PathBuf> {
        self.write_snapshot(ranks, p, solver, next_output, true)
    }

    /// A guard's snapshot is `snap_NNNNNN_guard.h5`, so that a run continued from an earlier
    /// file, which numbers its snapshots from there, does not write over it.
    fn write_snapshot(
        &mut self,
        ranks: &Ranks,
        p: &Particles,
        solver: SolverState,
        next_output: f64,
        stopped_by_guard: bool,
    ) -> Result<PathBuf> {
        let name = format!(
            "snap_{:06}{}.h5",
            self.written.len(),
            if stopped_by_guard { "_guard" } else { "" }
        );
        self.written.push((name.clone(), solver.step, solver.time));
        let state = RunState {
            solver,
            next_output,
            snapshots: self.written.clone(),
            wall_seconds: self.wall_seconds(ranks),
            stopped_by_guard,
        };
        let path = self.write(ranks, p, &name, &state)?;
        if ranks.rank() == 0 {
            self.write_xdmf()?;
        }
        Ok(path)
    }

    /// Write a checkpoint collectively and delete all but the newest `keep` checkpoints.
    pub fn checkpoint(
        &mut self,
        ranks: &Ranks,
        p: &Particles,
        solver: SolverState,
        next_output: f64,
        keep: usize,
    ) -> Result<PathBuf> {
        let name = format!("checkpoint_{:010}.h5", solver.step);
        let state = RunState {
            solver,
            next_output,
            snapshots: self.written.clone(),
            wall_seconds: self.wall_seconds(ranks),
            stopped_by_guard: false,
        };
        let path = self.write(ranks, p, &name, &state)?;
        if ranks.rank() == 0 {
            let mut old: Vec<PathBuf> = std::fs::read_dir(&self.dir)?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|q| {
                    q.file_name()
                        .and_then(|n| n.to_str())
                        .is_some_and(|n| n.starts_with("checkpoint_") && n.ends_with(".h5"))
                })
                .collect();
            old.sort();
            for q in &old[..old.len().saturating_sub(keep)] {
                std::fs::remove_file(q)
                    .with_context(|| format!("removing the old checkpoint {}", q.display()))?;
            }
        }
        ranks.barrier();
        Ok(path)
    }

    /// Write `name` under a temporary name and rename it into place once complete and closed,
    /// so a run killed at any moment leaves every earlier file whole and no partial file under
    /// a restart file's name.
    fn write(&self, ranks: &Ranks, p: &Particles, name: &str, state: &RunState) -> Result<PathBuf> {
        let path = self.dir.join(name);
        let partial = self.dir.join(format!("{name}.partial"));
        let plan = Redistribution::new(ranks, p, self.total);
        let mut checksum = [self.checksum(p)];
        ranks.sum_u64(&mut checksum);
        let attrs = Attributes {
            step: state.solver.step,
            time: state.solver.time,
            state: serde_json::to_string(state)?,
            checksum: checksum[0],
            case_text: &self.case_text,
        };
        write_file(ranks, &partial, &self.fields, self.total, &plan, p, &attrs)
            .with_context(|| format!("writing {}", partial.display()))?;
        if ranks.rank() == 0 {
            std::fs::rename(&partial, &path)
                .with_context(|| format!("renaming {} into place", partial.display()))?;
        }
        ranks.barrier();
        Ok(path)
    }

    /// This rank's part of the file's checksum (`restart::checksum` of the owned particles'
    /// records, which sums over records in any order), a chunk of records at a time.
    fn checksum(&self, p: &Particles) -> u64 {
        let fields: Vec<Field> = self.fields.iter().map(|(f, _)| *f).collect();
        let width: usize = self.fields.iter().map(|(_, w)| w).sum();
        let (mut idx, mut records) = (Vec::new(), Vec::new());
        let mut sum = 0u64;
        for first in (0..p.n_owned).step_by(1024) {
            idx.clear();
            idx.extend(first..p.n_owned.min(first + 1024));
            records.clear();
            p.pack_records(&idx, &fields, &mut records);
            sum = sum.wrapping_add(restart::checksum(&records, width));
        }
        sum
    }

    /// `snapshots.xmf`: a temporal collection ParaView opens directly.
    fn write_xdmf(&self) -> Result<()> {
        let n = self.total;
        let mut x = String::new();
        writeln!(x, "<?xml version=\"1.0\" ?>\n<Xdmf Version=\"3.0\">\n <Domain>")?;
        writeln!(
            x,
            "  <Grid Name=\"particles\" GridType=\"Collection\" CollectionType=\"Temporal\">"
        )?;
        for (file, step, time) in &self.written {
            writeln!(x, "   <Grid Name=\"step {step}\" GridType=\"Uniform\">\n    <Time Value=\"{time:e}\"/>")?;
            // One vertex cell per particle, its connectivity the gid dataset (0..n-1 in file
            // order): without connectivity ParaView's Xdmf3 readers make no cells, and draw nothing.
            writeln!(x, "    <Topology TopologyType=\"Polyvertex\" NumberOfElements=\"{n}\" NodesPerElement=\"1\">")?;
            writeln!(x, "     <DataItem Dimensions=\"{n}\" NumberType=\"UInt\" Precision=\"8\" Format=\"HDF\">{file}:/gid</DataItem>\n    </Topology>")?;
            let geom = if DIM == 2 { "XY" } else { "XYZ" };
            writeln!(x, "    <Geometry GeometryType=\"{geom}\">")?;
            writeln!(x, "     <DataItem Dimensions=\"{n} {DIM}\" NumberType=\"Float\" Precision=\"8\" Format=\"HDF\">{file}:/position</DataItem>\n    </Geometry>")?;
            for (f, w) in &self.fields {
                if *f == Field::Position {
                    continue;
                }
                let (kind, dims) = if *w == 1 {
                    ("Scalar", format!("{n}"))
                } else {
                    ("Vector", format!("{n} {w}"))
                };
                let (ty, prec) = match f {
                    Field::Gid => ("UInt", 8),
                    Field::Kind => ("UChar", 1),
                    _ => ("Float", 8),
                };
                writeln!(
                    x,
                    "    <Attribute Name=\"{}\" AttributeType=\"{kind}\" Center=\"Node\">",
                    f.name()
                )?;
                writeln!(x, "     <DataItem Dimensions=\"{dims}\" NumberType=\"{ty}\" Precision=\"{prec}\" Format=\"HDF\">{file}:/{}</DataItem>\n    </Attribute>", f.name())?;
            }
            writeln!(x, "   </Grid>")?;
        }
        writeln!(x, "  </Grid>\n </Domain>\n</Xdmf>")?;
        let tmp = self.dir.join("snapshots.xmf.tmp");
        std::fs::write(&tmp, x)?;
        std::fs::rename(&tmp, self.dir.join("snapshots.xmf"))?;
        Ok(())
    }
}

/// Where owned particles go for writing: each to the rank that holds its block of global ids,
/// which places it at its row of that block.
struct Redistribution {
    /// The owned particles sent to each rank, in sending order.
    to: Vec<Vec<usize>>,
    /// This rank's first global id and block length.
    start: u64,
    count: usize,
    /// The block row of each particle this rank receives, in receiving order.
    rows: Vec<usize>,
}

impl Redistribution {
    /// The plan for `p`'s owned particles of `total` (collective: the global ids are sent once).
    fn new(ranks: &Ranks, p: &Particles, total: u64) -> Self {
        let size = ranks.size() as u64;
        let block_start = |r: u64| r * total / size;
        let starts: Vec<u64> = (0..size).map(block_start).collect();
        let mut to: Vec<Vec<usize>> = vec![Vec::new(); size as usize];
        for i in 0..p.n_owned {
            to[starts.partition_point(|&s| s <= p.gid[i]) - 1].push(i);
        }
        let gids = to
            .iter()
            .map(|owned| owned.iter().map(|&i| f64::from_bits(p.gid[i])).collect())
            .collect();
        let start = block_start(ranks.rank() as u64);
        let rows = ranks
            .all_to_all_words(gids)
            .into_iter()
            .map(|g| (g.to_bits() - start) as usize)
            .collect();
        Self { to, start, count: (block_start(ranks.rank() as u64 + 1) - start) as usize, rows }
    }

    /// This rank's block of field `f`, rows in global-id order (collective: every rank asks for
    /// the same fields in the same order).
    fn block(&self, ranks: &Ranks, p: &Particles, f: Field) -> Vec<f64> {
        let column = p.column(f).expect("a field the writer lists");
        let w = column.width();
        let per_rank = self.to.iter().map(|owned| {
            let mut buf = vec![0.0; owned.len() * w];
            column.write_records(owned, &mut buf, w, 0);
            buf
        });
        let recv = ranks.all_to_all_words(per_rank.collect());
        let mut block = vec![0.0; self.count * w];
        for (&row, values) in self.rows.iter().zip(recv.chunks_exact(w)) {
            block[row * w..(row + 1) * w].copy_from_slice(values);
        }
        block
    }
}

/// The file attributes besides ranks.
struct Attributes<'a> {
    step: u64,
    time: f64,
    state: String,
    checksum: u64,
    case_text: &'a str,
}

fn write_file(
    ranks: &Ranks,
    path: &Path,
    fields: &[(Field, usize)],
    total: u64,
    plan: &Redistribution,
    p: &Particles,
    attrs: &Attributes,
) -> Result<()> {
    let (start, count) = (plan.start, plan.count);
    let file = ranks.create_file(path)?;
    file.new_attr::<u64>().create("step")?.write_scalar(&attrs.step)?;
    file.new_attr::<f64>().create("time")?.write_scalar(&attrs.time)?;
    file.new_attr::<u64>().create("ranks")?.write_scalar(&(ranks.size() as u64))?;
    let text =
        |s: &str| s.parse::<VarLenUnicode>().map_err(|e| anyhow::anyhow!("attribute text: {e:?}"));
    file.new_attr::<VarLenUnicode>().create("case")?.write_scalar(&text(attrs.case_text)?)?;
    file.new_attr::<VarLenUnicode>().create("format")?.write_scalar(&text(restart::FORMAT)?)?;
    file.new_attr::<u64>().create("format_version")?.write_scalar(&restart::FORMAT_VERSION)?;
    file.new_attr::<VarLenUnicode>().create("state")?.write_scalar(&text(&attrs.state)?)?;
    file.new_attr::<u64>().create("checksum")?.write_scalar(&attrs.checksum)?;
    for &(f, fw) in fields {
        let shape: Vec<usize> =
            if fw == 1 { vec![total as usize] } else { vec![total as usize, fw] };
        let block = plan.block(ranks, p, f);
        let ds;
        match f {
            Field::Gid => {
                ds = file.new_dataset::<u64>().shape(shape).create(f.name())?;
                let data: Vec<u64> = block.iter().map(|x| x.to_bits()).collect();
                collective_write(
                    &ds,
                    *h5t::H5T_NATIVE_UINT64,
                    start,
                    count,
                    fw,
                    data.as_ptr().cast(),
                )?;
            }
            Field::Kind => {
                ds = file.new_dataset::<u8>().shape(shape).create(f.name())?;
                let data: Vec<u8> = block.iter().map(|&x| x as u8).collect();
                collective_write(
                    &ds,
                    *h5t::H5T_NATIVE_UINT8,
                    start,
                    count,
                    fw,
                    data.as_ptr().cast(),
                )?;
            }
            _ => {
                ds = file.new_dataset::<f64>().shape(shape).create(f.name())?;
                collective_write(
                    &ds,
                    *h5t::H5T_NATIVE_DOUBLE,
                    start,
                    count,
                    fw,
                    block.as_ptr().cast(),
                )?;
            }
        }
        ds.new_attr::<VarLenUnicode>().create("units")?.write_scalar(
            &f.units().parse::<VarLenUnicode>().map_err(|e| anyhow::anyhow!("{e:?}"))?,
        )?;
    }
    file.close()?;
    Ok(())
}

/// Rows `start..start+count` of `ds` (each `width` wide) from `data`, as one collective MPI-IO
/// write. hdf5-metno's `write_slice` is an independent MPI-IO write, and compressed datasets
/// need collective ones, so this goes through hdf5-sys with a collective transfer list.
fn collective_write(
    ds: &hdf5::Dataset,
    mem_type: hdf5_sys::h5i::hid_t,
    start: u64,
    count: usize,
    width: usize,
    data: *const std::ffi::c_void,
) -> Result<()> {
    let rank = if width == 1 { 1 } else { 2 };
    let st: [h5::hsize_t; 2] = [start, 0];
    let cnt: [h5::hsize_t; 2] = [count as u64, width as u64];
    let one: [h5::hsize_t; 2] = [1, width as u64];
    // SAFETY: ids are created and closed here; `data` holds count*width elements of mem_type.
    unsafe {
        let fspace = h5d::H5Dget_space(ds.id());
        let mspace;
        if count > 0 {
            h5s::H5Sselect_hyperslab(
                fspace,
                h5s::H5S_seloper_t::H5S_SELECT_SET,
                st.as_ptr(),
                std::ptr::null(),
                cnt.as_ptr(),
                std::ptr::null(),
            );
            mspace = h5s::H5Screate_simple(rank, cnt.as_ptr(), std::ptr::null());
        } else {
            h5s::H5Sselect_none(fspace);
            mspace = h5s::H5Screate_simple(rank, one.as_ptr(), std::ptr::null());
            h5s::H5Sselect_none(mspace);
        }
        let dxpl = h5p::H5Pcreate(*h5p::H5P_CLS_DATASET_XFER);
        h5p::H5Pset_dxpl_mpio(dxpl, h5p::H5FD_mpio_xfer_t::H5FD_MPIO_COLLECTIVE);
        let status = h5d::H5Dwrite(ds.id(), mem_type, mspace, fspace, dxpl, data);
        h5p::H5Pclose(dxpl);
        h5s::H5Sclose(mspace);
        h5s::H5Sclose(fspace);
        ensure!(status >= 0, "collective H5Dwrite failed");
    }
    Ok(())
}
