//! The per-tick time series of a run, in one flat preallocated buffer.
//!
//! A row is a fixed set of fields whose widths depend on the joint count n, the
//! controller's space dimension m and the arm's task dimension t (2 planar, 3 spatial); rows are appended without allocation up to the capacity
//! given at creation, so the recorder can sit inside a control loop.

use std::io::{self, Write};

/// The fields of a row, in column order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Field {
    /// Time t_k, s.
    T,
    /// Joint angles, rad (n).
    Q,
    /// Joint rates, rad/s (n).
    Dq,
    /// End-effector position from the plant's true kinematics, m (t).
    X,
    /// Reference in the controller's space (m).
    Ref,
    /// Actual position in the controller's space (m): x in task space, q in joint space.
    Pos,
    /// Reference velocity and actual velocity in the controller's space (m each).
    RefVel,
    Vel,
    /// Tracking error ref - pos (m).
    E,
    /// |e|.
    ENorm,
    /// Joint torque applied over [t_k, t_k+1], N m (n).
    Tau,
    /// The controller's M, C, G estimates in its space (m x m row-major, m x m, m).
    MHat,
    CHat,
    GHat,
    /// The plant's true M, C, G in the controller's space (same shapes).
    MTrue,
    CTrue,
    GTrue,
    /// Frobenius norms of the M, C, G network weights (3).
    WeightNorm,
}

impl Field {
    pub const ALL: [Field; 18] = [
        Field::T,
        Field::Q,
        Field::Dq,
        Field::X,
        Field::Ref,
        Field::Pos,
        Field::RefVel,
        Field::Vel,
        Field::E,
        Field::ENorm,
        Field::Tau,
        Field::MHat,
        Field::CHat,
        Field::GHat,
        Field::MTrue,
        Field::CTrue,
        Field::GTrue,
        Field::WeightNorm,
    ];

    /// Column-name stem.
    pub fn name(self) -> &'static str {
        match self {
            Field::T => "t",
            Field::Q => "q",
            Field::Dq => "dq",
            Field::X => "x",
            Field::Ref => "ref",
            Field::Pos => "pos",
            Field::RefVel => "ref_vel",
            Field::Vel => "vel",
            Field::E => "e",
            Field::ENorm => "e_norm",
            Field::Tau => "tau",
            Field::MHat => "m_hat",
            Field::CHat => "c_hat",
            Field::GHat => "g_hat",
            Field::MTrue => "m_true",
            Field::CTrue => "c_true",
            Field::GTrue => "g_true",
            Field::WeightNorm => "w_norm",
        }
    }

    /// Width of the field for n joints, space dimension m and task dimension t (the tip's
    /// position: 2 for a planar arm, 3 for a spatial one).
    pub fn width(self, n: usize, m: usize, t: usize) -> usize {
        match self {
            Field::T | Field::ENorm => 1,
            Field::Q | Field::Dq | Field::Tau => n,
            Field::X => t,
            Field::Ref
            | Field::Pos
            | Field::RefVel
            | Field::Vel
            | Field::E
            | Field::GHat
            | Field::GTrue => m,
            Field::MHat | Field::CHat | Field::MTrue | Field::CTrue => m * m,
            Field::WeightNorm => 3,
        }
    }
}

#[derive(Debug, Clone)]
pub struct Trace {
    joints: usize,
    dim: usize,
    task: usize,
    offsets: [usize; Field::ALL.len()],
    width: usize,
    data: Vec<f64>,
    /// Rows of the run's tracking window (its duration): the metrics' rows. The rows after
    /// it are the run's end, the arm brought to rest (shown, not measured).
    tracked: usize,
}

impl Trace {
    /// The bytes a trace of `rows` rows holds (`None` beyond `u64`).
    pub fn bytes_for(joints: usize, dim: usize, task: usize, rows: u64) -> Option<u64> {
        let width: usize = Field::ALL.iter().map(|f| f.width(joints, dim, task)).sum();
        rows.checked_mul(width as u64)?.checked_mul(8)
    }

    /// An empty trace for n joints, space dimension m and task dimension t (see
    /// [`Field::width`]) with room for `rows` rows.
    pub fn with_capacity(joints: usize, dim: usize, task: usize, rows: usize) -> Self {
        let mut offsets = [0; Field::ALL.len()];
        let mut width = 0;
        for (i, f) in Field::ALL.iter().enumerate() {
            offsets[i] = width;
            width += f.width(joints, dim, task);
        }
        Self {
            joints,
            dim,
            task,
            offsets,
            width,
            data: Vec::with_capacity(width * rows),
            tracked: usize::MAX,
        }
    }

    /// The rows from here on are after the tracking window (the run's end).
    pub fn end_tracking(&mut self) {
        self.tracked = self.tracked.min(self.rows());
    }

    /// The rows the metrics cover: those of the tracking window.
    pub fn tracked_rows(&self) -> usize {
        self.rows().min(self.tracked)
    }

    pub fn joints(&self) -> usize {
        self.joints
    }

    pub fn dim(&self) -> usize {
        self.dim
    }

    pub fn rows(&self) -> usize {
        self.data.len() / self.width
    }

    fn span(&self, f: Field) -> (usize, usize) {
        (
            self.offsets[f as usize],
            f.width(self.joints, self.dim, self.task),
        )
    }

    /// Appends a zeroed row and returns it for filling. No allocation within capacity.
    pub fn push_row(&mut self) -> RowMut<'_> {
        let start = self.data.len();
        self.data.resize(start + self.width, 0.0);
        RowMut { trace: self, start }
    }

    /// One field of one row.
    pub fn get(&self, row: usize, f: Field) -> &[f64] {
        let (off, w) = self.span(f);
        let at = row * self.width + off;
        &self.data[at..at + w]
    }

    /// Component `i` of field `f` over all rows.
    pub fn series(&self, f: Field, i: usize) -> impl Iterator<Item = f64> + '_ {
        let (off, w) = self.span(f);
        assert!(i < w, "{} has {w} components, asked for {i}", f.name());
        self.data
            .chunks_exact(self.width)
            .map(move |row| row[off + i])
    }

    /// Column names: `t`, `q1`, `q2`, ..., `m_hat11`, `m_hat12`, ... (1-based, as in the paper).
    pub fn header(&self) -> Vec<String> {
        let mut names = Vec::with_capacity(self.width);
        for f in Field::ALL {
            let w = f.width(self.joints, self.dim, self.task);
            let square = matches!(f, Field::MHat | Field::CHat | Field::MTrue | Field::CTrue);
            for i in 0..w {
                names.push(match (w, square) {
                    (1, _) => f.name().to_owned(),
                    (_, true) => format!("{}{}{}", f.name(), i / self.dim + 1, i % self.dim + 1),
                    _ => format!("{}{}", f.name(), i + 1),
                });
            }
        }
        names
    }

    /// Writes the trace as CSV with a header row.
    pub fn write_csv(&self, out: impl Write) -> io::Result<()> {
        let mut out = io::BufWriter::new(out);
        writeln!(out, "{}", self.header().join(","))?;
        for row in self.data.chunks_exact(self.width) {
            for (i, v) in row.iter().enumerate() {
                if i > 0 {
                    out.write_all(b",")?;
                }
                write!(out, "{v}")?;
            }
            out.write_all(b"\n")?;
        }
        out.flush()
    }
}

/// A row being filled.
pub struct RowMut<'a> {
    trace: &'a mut Trace,
    start: usize,
}

impl RowMut<'_> {
    /// The slot of field `f` in this row.
    pub fn field(&mut self, f: Field) -> &mut [f64] {
        let (off, w) = self.trace.span(f);
        let at = self.start + off;
        &mut self.trace.data[at..at + w]
    }

    /// Copies `values` (an iterator of the field's width, e.g. a nalgebra vector's or
    /// matrix's row-major entries) into field `f`.
    pub fn set(&mut self, f: Field, values: impl IntoIterator<Item = f64>) {
        let slot = self.field(f);
        let mut n = 0;
        for (dst, v) in slot.iter_mut().zip(values) {
            *dst = v;
            n += 1;
        }
        debug_assert_eq!(n, slot.len(), "field {} filled partially", f.name());
    }
}
