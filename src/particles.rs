//! Structure-of-arrays particle storage: owned particles first, halo copies after them, a global
//! id on every particle. Fields an effect does not need are absent (`None`), and then have no
//! halo traffic and no output dataset.

use crate::math::{Vector, DIM};

/// Particle kind: `FLUID`, or `1 + g` for a wall particle of wall group `g`.
pub type Kind = u8;
/// The kind of fluid particles.
pub const FLUID: Kind = 0;

/// A per-particle field, named for halo exchange, migration and output.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Field {
    /// Global id (unique, fixed for the run).
    Gid,
    /// Particle kind.
    Kind,
    /// Position r (m).
    Position,
    /// Velocity v (m/s); for wall particles the mirrored no-slip velocity of Adami 2012.
    Velocity,
    /// Acceleration dv/dt (m/s^2).
    Acceleration,
    /// Number density n (1/m^DIM).
    NumberDensity,
    /// Pressure p (Pa).
    Pressure,
    /// Specific internal energy U (J/kg).
    Energy,
    /// dU/dt (W/kg).
    EnergyRate,
    /// Temperature T = U/c_p (K).
    Temperature,
    /// Particle shifting direction -A h grad C (1): the drift adds it times |v|max dt.
    Shift,
    /// Thermal conductivity k (W/(m K)), where the case gives conductivity regions.
    Conductivity,
}

impl Field {
    /// Dataset name in the output.
    pub fn name(self) -> &'static str {
        match self {
            Field::Gid => "gid",
            Field::Kind => "kind",
            Field::Position => "position",
            Field::Velocity => "velocity",
            Field::Acceleration => "acceleration",
            Field::NumberDensity => "number_density",
            Field::Pressure => "pressure",
            Field::Energy => "internal_energy",
            Field::EnergyRate => "internal_energy_rate",
            Field::Temperature => "temperature",
            Field::Shift => "shifting_direction",
            Field::Conductivity => "conductivity",
        }
    }
    /// Units of the field, as written to the output.
    pub fn units(self) -> &'static str {
        match self {
            Field::Gid | Field::Kind => "1",
            Field::Position => "m",
            Field::Velocity => "m/s",
            Field::Acceleration => "m/s^2",
            Field::NumberDensity => "1/m^d",
            Field::Pressure => "Pa",
            Field::Energy => "J/kg",
            Field::EnergyRate => "W/kg",
            Field::Temperature => "K",
            Field::Shift => "1",
            Field::Conductivity => "W/(m K)",
        }
    }
}

/// One column of per-particle data, with the operations migration and halo exchange need.
/// Everything is packed as f64 words; integers travel bit-exactly. Packed particles are records
/// of `stride` words, this column's `width()` words at `offset` in each; a column moves all the
/// records at once, with no call per particle.
pub trait Column {
    /// f64 words per particle.
    fn width(&self) -> usize;
    /// Write particle `idx[k]` into record k of `records`, which holds at least `idx.len()`.
    fn write_records(&self, idx: &[usize], records: &mut [f64], stride: usize, offset: usize);
    /// Append a particle read from each whole record of `records`.
    fn extend_from_records(&mut self, records: &[f64], stride: usize, offset: usize);
    /// Overwrite particles `first..` from the whole records, one each, as far as the column
    /// goes.
    fn set_from_records(&mut self, first: usize, records: &[f64], stride: usize, offset: usize);
    /// Append `n` zeros (a field a halo copy does not carry).
    fn extend_zeros(&mut self, n: usize);
    /// Keep the particles whose `keep` entry is true, in order; entries past `keep` are dropped.
    fn retain_mask(&mut self, keep: &[bool]);
    /// Drop everything from index `n` on.
    fn truncate(&mut self, n: usize);
    /// Reorder by the permutation `cycles` (new element k is old element `order[k]`).
    fn permute(&mut self, cycles: &Cycles);
}

fn retain_by<T: Copy>(v: &mut Vec<T>, keep: &[bool]) {
    let mut k = 0;
    v.retain(|_| {
        let r = keep.get(k).copied().unwrap_or(false);
        k += 1;
        r
    });
}

/// A permutation (new element k is old element `order[k]`) as its cycles, to apply to many
/// columns in place, so that no second copy of a column is made. The cycles are found once; a
/// column then takes each cycle's moves in a sequence known in advance, so its loads do not wait
/// on one another (walking `order` itself in every column took the first cell order of 1M
/// particles 1.5 s longer than a gather into a new column).
pub struct Cycles {
    /// The length of the order.
    len: usize,
    /// The elements of every cycle longer than one, cycle after cycle: k, order[k], ...
    walk: Vec<u32>,
    /// Where each cycle starts in `walk`, and its end.
    starts: Vec<u32>,
}

impl Cycles {
    /// The cycles of `order`, which must be a permutation of 0..order.len().
    pub fn of(order: &[u32]) -> Self {
        assert!(u32::try_from(order.len()).is_ok(), "fewer than 2^32 particles on a rank");
        let mut done = vec![0u64; order.len().div_ceil(64)];
        let (mut walk, mut starts) = (Vec::new(), vec![0u32]);
        for first in 0..order.len() {
            if done[first / 64] >> (first % 64) & 1 == 1 || order[first] as usize == first {
                continue;
            }
            let mut k = first;
            loop {
                assert!(
                    done[k / 64] >> (k % 64) & 1 == 0,
                    "the order is not a permutation: {k} comes twice"
                );
                done[k / 64] |= 1 << (k % 64);
                walk.push(k as u32);
                k = order[k] as usize;
                if k == first {
                    break;
                }
            }
            starts.push(walk.len() as u32);
        }
        Self { len: order.len(), walk, starts }
    }

    /// Permute `v`, which is as long as the order.
    fn apply<T: Copy>(&self, v: &mut [T]) {
        assert_eq!(v.len(), self.len, "a column as long as the order");
        for c in self.starts.windows(2) {
            let cycle = &self.walk[c[0] as usize..c[1] as usize];
            let first = v[cycle[0] as usize];
            for m in cycle.windows(2) {
                v[m[0] as usize] = v[m[1] as usize];
            }
            v[cycle[cycle.len() - 1] as usize] = first;
        }
    }
}

/// A per-particle value as f64 words: integers bit for bit, a vector component by component.
pub trait Word: Copy {
    /// Words per value (at most `DIM`).
    const WIDTH: usize;
    /// The value's words into `out` (`WIDTH` of them).
    fn write(self, out: &mut [f64]);
    /// The value of the words `src` (`WIDTH` of them).
    fn read(src: &[f64]) -> Self;
}

impl Word for f64 {
    const WIDTH: usize = 1;
    fn write(self, out: &mut [f64]) {
        out[0] = self;
    }
    fn read(src: &[f64]) -> Self {
        src[0]
    }
}

impl Word for u64 {
    const WIDTH: usize = 1;
    fn write(self, out: &mut [f64]) {
        out[0] = f64::from_bits(self);
    }
    fn read(src: &[f64]) -> Self {
        src[0].to_bits()
    }
}

impl Word for u8 {
    const WIDTH: usize = 1;
    fn write(self, out: &mut [f64]) {
        out[0] = self as f64;
    }
    fn read(src: &[f64]) -> Self {
        src[0] as u8
    }
}

impl Word for Vector {
    const WIDTH: usize = DIM;
    fn write(self, out: &mut [f64]) {
        out[..DIM].copy_from_slice(self.as_slice());
    }
    fn read(src: &[f64]) -> Self {
        Vector::from_column_slice(&src[..DIM])
    }
}

impl<T: Word> Column for Vec<T> {
    fn width(&self) -> usize {
        T::WIDTH
    }
    fn write_records(&self, idx: &[usize], records: &mut [f64], stride: usize, offset: usize) {
        for (&i, rec) in idx.iter().zip(records.chunks_exact_mut(stride)) {
            self[i].write(&mut rec[offset..]);
        }
    }
    fn extend_from_records(&mut self, records: &[f64], stride: usize, offset: usize) {
        self.extend(records.chunks_exact(stride).map(|rec| T::read(&rec[offset..])));
    }
    fn set_from_records(&mut self, first: usize, records: &[f64], stride: usize, offset: usize) {
        for (x, rec) in self[first..].iter_mut().zip(records.chunks_exact(stride)) {
            *x = T::read(&rec[offset..]);
        }
    }
    fn extend_zeros(&mut self, n: usize) {
        self.resize(self.len() + n, T::read(&[0.0; DIM][..T::WIDTH]));
    }
    fn retain_mask(&mut self, keep: &[bool]) {
        retain_by(self, keep)
    }
    fn truncate(&mut self, n: usize) {
        Vec::truncate(self, n)
    }
    fn permute(&mut self, cycles: &Cycles) {
        cycles.apply(self)
    }
}

/// All particles a rank holds: `n_owned` owned ones, then halo copies.
#[derive(Debug, Clone, Default)]
pub struct Particles {
    /// Number of owned particles (indices `0..n_owned`); the rest are halo copies.
    pub n_owned: usize,
    /// Global id.
    pub gid: Vec<u64>,
    /// Kind: `FLUID` or a wall group.
    pub kind: Vec<Kind>,
    /// Position (m).
    pub pos: Vec<Vector>,
    /// Velocity (m/s), present when the particles move.
    pub vel: Option<Vec<Vector>>,
    /// Acceleration (m/s^2), present when the momentum equation is solved.
    pub acc: Option<Vec<Vector>>,
    /// Number density (1/m^d).
    pub n: Vec<f64>,
    /// Pressure (Pa), present when the momentum equation is solved.
    pub p: Option<Vec<f64>>,
    /// Specific internal energy (J/kg), present when heat is transported.
    pub energy: Option<Vec<f64>>,
    /// dU/dt (W/kg), present when heat is transported.
    pub energy_rate: Option<Vec<f64>>,
    /// Temperature (K), present when heat is transported.
    pub temp: Option<Vec<f64>>,
    /// Shifting direction -A h grad C (1), present with particle shifting.
    pub shift: Option<Vec<Vector>>,
    /// Conductivity (W/(m K)), present when the case has conductivity regions.
    pub conductivity: Option<Vec<f64>>,
}

impl Particles {
    /// Empty storage with the optional fields switched on as asked.
    pub fn new(momentum: bool, thermal: bool, shifting: bool, conductivity: bool) -> Self {
        Self {
            vel: momentum.then(Vec::new),
            acc: momentum.then(Vec::new),
            p: momentum.then(Vec::new),
            energy: thermal.then(Vec::new),
            energy_rate: thermal.then(Vec::new),
            temp: thermal.then(Vec::new),
            shift: shifting.then(Vec::new),
            conductivity: conductivity.then(Vec::new),
            ..Default::default()
        }
    }

    /// Owned plus halo.
    pub fn len(&self) -> usize {
        self.gid.len()
    }

    /// True when no particle is held.
    pub fn is_empty(&self) -> bool {
        self.gid.is_empty()
    }

    /// The fields present, in a fixed order.
    pub fn fields(&self) -> Vec<Field> {
        let mut f = vec![Field::Gid, Field::Kind, Field::Position];
        if self.vel.is_some() {
            f.extend([Field::Velocity, Field::Acceleration]);
        }
        f.push(Field::NumberDensity);
        if self.p.is_some() {
            f.push(Field::Pressure);
        }
        if self.energy.is_some() {
            f.extend([Field::Energy, Field::EnergyRate, Field::Temperature]);
        }
        if self.shift.is_some() {
            f.push(Field::Shift);
        }
        if self.conductivity.is_some() {
            f.push(Field::Conductivity);
        }
        f
    }

    /// A present field as a column.
    pub fn column(&self, f: Field) -> Option<&dyn Column> {
        Some(match f {
            Field::Gid => &self.gid,
            Field::Kind => &self.kind,
            Field::Position => &self.pos,
            Field::Velocity => self.vel.as_ref()?,
            Field::Acceleration => self.acc.as_ref()?,
            Field::NumberDensity => &self.n,
            Field::Pressure => self.p.as_ref()?,
            Field::Energy => self.energy.as_ref()?,
            Field::EnergyRate => self.energy_rate.as_ref()?,
            Field::Temperature => self.temp.as_ref()?,
            Field::Shift => self.shift.as_ref()?,
            Field::Conductivity => self.conductivity.as_ref()?,
        })
    }

    /// A present field as a mutable column.
    pub fn column_mut(&mut self, f: Field) -> Option<&mut dyn Column> {
        Some(match f {
            Field::Gid => &mut self.gid,
            Field::Kind => &mut self.kind,
            Field::Position => &mut self.pos,
            Field::Velocity => self.vel.as_mut()?,
            Field::Acceleration => self.acc.as_mut()?,
            Field::NumberDensity => &mut self.n,
            Field::Pressure => self.p.as_mut()?,
            Field::Energy => self.energy.as_mut()?,
            Field::EnergyRate => self.energy_rate.as_mut()?,
            Field::Temperature => self.temp.as_mut()?,
            Field::Shift => self.shift.as_mut()?,
            Field::Conductivity => self.conductivity.as_mut()?,
        })
    }

    /// f64 words per particle for `fields`.
    pub fn width(&self, fields: &[Field]) -> usize {
        fields.iter().filter_map(|&f| self.column(f)).map(|c| c.width()).sum()
    }

    /// Append particle `i`'s `fields` to `buf`.
    pub fn pack(&self, i: usize, fields: &[Field], buf: &mut Vec<f64>) {
        self.pack_records(&[i], fields, buf);
    }

    /// The records of particles `idx` with `fields`, in a buffer of their own (see
    /// `pack_records`).
    pub fn records(&self, idx: &[usize], fields: &[Field]) -> Vec<f64> {
        let mut buf = Vec::new();
        self.pack_records(idx, fields, &mut buf);
        buf
    }

    /// Append the records of particles `idx` with `fields` (in that order) to `buf`, one field
    /// of every particle at a time.
    pub fn pack_records(&self, idx: &[usize], fields: &[Field], buf: &mut Vec<f64>) {
        let stride = self.width(fields);
        let start = buf.len();
        buf.resize(start + idx.len() * stride, 0.0);
        let records = &mut buf[start..];
        let mut offset = 0;
        for c in fields.iter().filter_map(|&f| self.column(f)) {
            c.write_records(idx, records, stride, offset);
            offset += c.width();
        }
    }

    /// Append particles packed with `fields` (as `pack_records` wrote them, in the order of
    /// `fields()`); the other fields present start at zero.
    pub fn push_packed(&mut self, buf: &[f64], fields: &[Field]) {
        let stride = self.width(fields);
        debug_assert!(
            self.fields().iter().filter(|f| fields.contains(f)).eq(fields.iter()),
            "fields out of order"
        );
        let n = buf.len() / stride;
        let mut offset = 0;
        for f in self.fields() {
            let c = self.column_mut(f).expect("field listed by fields()");
            if fields.contains(&f) {
                c.extend_from_records(buf, stride, offset);
                offset += c.width();
            } else {
                c.extend_zeros(n);
            }
        }
    }

    /// Overwrite `fields` of particles `first..` from records packed with them.
    pub fn set_packed(&mut self, first: usize, fields: &[Field], buf: &[f64]) {
        let stride = self.width(fields);
        let mut offset = 0;
        for &f in fields {
            if let Some(c) = self.column_mut(f) {
                c.set_from_records(first, buf, stride, offset);
                offset += c.width();
            }
        }
    }

    /// Drop the halo copies.
    pub fn drop_halo(&mut self) {
        let n = self.n_owned;
        for f in self.fields() {
            self.column_mut(f).expect("present").truncate(n);
        }
    }

    /// Keep only the owned particles marked in `keep` (halo must have been dropped).
    pub fn retain_owned(&mut self, keep: &[bool]) {
        for f in self.fields() {
            self.column_mut(f).expect("present").retain_mask(keep);
        }
        self.n_owned = self.len();
    }

    /// Reorder all particles (owned and halo alike): new k is old `order[k]`.
    pub fn permute(&mut self, order: &[u32]) {
        assert_eq!(order.len(), self.len(), "a new place for every particle");
        let cycles = Cycles::of(order);
        for f in self.fields() {
            self.column_mut(f).expect("present").permute(&cycles);
        }
    }

    /// Append one particle with the given base state (`conductivity` where the field is
    /// present); the derived fields start at zero.
    pub fn push(
        &mut self,
        gid: u64,
        kind: Kind,
        pos: Vector,
        vel: Vector,
        thermal: [f64; 2],
        conductivity: f64,
    ) {
        let [energy, temp] = thermal;
        self.gid.push(gid);
        self.kind.push(kind);
        self.pos.push(pos);
        if let Some(v) = &mut self.vel {
            v.push(vel);
        }
        self.n.push(0.0);
        if let Some(a) = &mut self.acc {
            a.push(Vector::zeros());
        }
        if let Some(p) = &mut self.p {
            p.push(0.0);
        }
        if let Some(u) = &mut self.energy {
            u.push(energy);
        }
        if let Some(r) = &mut self.energy_rate {
            r.push(0.0);
        }
        if let Some(t) = &mut self.temp {
            t.push(temp);
        }
        if let Some(s) = &mut self.shift {
            s.push(Vector::zeros());
        }
        if let Some(k) = &mut self.conductivity {
            k.push(conductivity);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The in-place permutation is the gather `new[k] = old[order[k]]`, for the identity, one
    /// cycle through everything, swaps, and shuffles of lengths across the marks' 64-bit words.
    #[test]
    fn permuting_in_place_is_the_gather() {
        let mut seed = 12345u64;
        let mut next = move || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 33) as usize
        };
        for n in [0, 1, 2, 63, 64, 65, 130, 1000] {
            let mut shuffled: Vec<u32> = (0..n as u32).collect();
            for k in (1..n).rev() {
                shuffled.swap(k, next() % (k + 1));
            }
            let rotated: Vec<u32> = (0..n).map(|k| ((k + 1) % n.max(1)) as u32).collect();
            let swapped: Vec<u32> = (0..n)
                .map(|k| (if k % 2 == 0 { (k + 1).min(n - 1) } else { k - 1 }) as u32)
                .collect();
            for order in [(0..n as u32).collect(), shuffled, rotated, swapped] {
                let old: Vec<f64> = (0..n).map(|k| k as f64 * 0.5 - 3.0).collect();
                let mut v = old.clone();
                Cycles::of(&order).apply(&mut v);
                assert_eq!(
                    v,
                    order.iter().map(|&k| old[k as usize]).collect::<Vec<_>>(),
                    "n = {n}, order {order:?}"
                );
            }
        }
        // An order that is not a permutation stops at once, rather than walking for ever.
        for bad in [vec![1, 2, 1], vec![1, 1], vec![0, 0]] {
            assert!(
                std::panic::catch_unwind(|| Cycles::of(&bad)).is_err(),
                "{bad:?} taken for a permutation"
            );
        }
    }

    /// Every field present takes the pushed particle, conductivity too.
    #[test]
    fn a_pushed_particle_is_in_every_field() {
        let mut a = Particles::new(true, true, true, true);
        a.push(7, 0, Vector::new(0.5, 0.5), Vector::zeros(), [1.0, 1.0], 0.25);
        assert_eq!(a.conductivity, Some(vec![0.25]), "conductivity");
    }

    #[test]
    fn pack_round_trip_is_bit_exact() {
        let mut a = Particles::new(true, true, false, true);
        a.push(u64::MAX - 3, 2, Vector::new(0.1, -2.5), Vector::new(1e-300, 3.0), [7.0, 0.25], 3.5);
        a.n_owned = 1;
        let fields = a.fields();
        let mut buf = Vec::new();
        a.pack(0, &fields, &mut buf);
        let mut b = Particles::new(true, true, false, true);
        b.push_packed(&buf, &fields);
        assert_eq!(b.gid, a.gid);
        assert_eq!(b.kind, a.kind);
        assert_eq!(b.pos, a.pos);
        assert_eq!(b.vel, a.vel);
        assert_eq!(b.temp, a.temp);
        assert_eq!(b.conductivity, a.conductivity);
    }
}
