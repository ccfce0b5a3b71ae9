//! The layers that networks are composed of, on plain buffers: [`Linear`] and the
//! recurrent [`Recurrent`] (an LSTM or a GRU cell). Each layer declares its
//! parameters once in a [`Layout`] (name, shape, initialisation, place in the
//! member's flat parameter vector), and has a `forward` that fills its cache and a
//! `backward` that goes from the cache and the output gradient to the input gradient,
//! adding to the parameter gradients. The gradient and Adam's moments are flat
//! vectors of the same layout, so nothing about a layer is listed twice.
//!
//! Where the time goes, and how it is kept small: every product is a GEMM over the
//! whole batch and, where the input allows, over all steps at once (a recurrent
//! layer's input gates for all steps, or once for an input that is the same at every
//! step); only the recurrent products run per step, and in the backward the weight
//! gradients are one GEMM each over all steps. The caches are sized on first use and
//! reused from batch to batch: no allocation per step.
//!
//! Row `t B + b` of a per-step buffer is batch row `b` at step `t`.

use super::activations::{gru_step_backward, gru_step_forward, lstm_step_backward, lstm_step_forward};
use super::ops::{add_column_sums, apply_mask, fill_rows, mask_rows, mm, mm_tn, transpose};
use rand::Rng;
use std::ops::Range;

/// How a parameter's entries start.
#[derive(Clone, Debug, PartialEq)]
pub enum Init {
    /// Uniform in `(-1/sqrt(fan_in), 1/sqrt(fan_in))`, plus `add` on the entries
    /// `offset` (an LSTM's forget gate bias starts at +1).
    Uniform { fan_in: usize, offset: Option<(Range<usize>, f32)> },
    /// These values.
    Values(Vec<f32>),
    /// Zeros (declared without allocating, so that a layout can be built from settings
    /// before they are checked against a file's tensors).
    Zeros,
}

impl Init {
    pub fn uniform(fan_in: usize) -> Self {
        Init::Uniform { fan_in, offset: None }
    }

    pub fn zeros() -> Self {
        Init::Zeros
    }
}

/// One named parameter of a member: its shape and its entries in the member's flat
/// parameter vector.
#[derive(Clone, Debug, PartialEq)]
pub struct Slot {
    pub name: String,
    pub shape: Vec<usize>,
    pub range: Range<usize>,
    pub init: Init,
}

/// The parameters of one member as the layers declared them, in declaration order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Layout {
    pub slots: Vec<Slot>,
    /// Scalar parameters of one member.
    pub len: usize,
}

impl Layout {
    /// Declares a parameter; returns where it lies in the member's vector.
    pub fn param(&mut self, name: String, shape: Vec<usize>, init: Init) -> Range<usize> {
        let n = shape.iter().try_fold(1usize, |n, &d| n.checked_mul(d)).unwrap_or(usize::MAX);
        if let Init::Values(v) = &init {
            assert_eq!(v.len(), n, "{name}: initial values for every entry");
        }
        let range = self.len..self.len.saturating_add(n);
        self.len = range.end;
        self.slots.push(Slot { name, shape, range: range.clone(), init });
        range
    }

    pub fn slot(&self, name: &str) -> Option<&Slot> {
        self.slots.iter().find(|s| s.name == name)
    }

    /// One member's initial parameters from `rng`: the slots drawn in the sorted order
    /// of their names (so that adding a layer does not reseed the others).
    pub fn init_member<R: Rng + ?Sized>(&self, rng: &mut R) -> Vec<f32> {
        let mut data = vec![0.0f32; self.len];
        let mut order: Vec<&Slot> = self.slots.iter().collect();
        order.sort_by(|a, b| a.name.cmp(&b.name));
        for slot in order {
            let dst = &mut data[slot.range.clone()];
            match &slot.init {
                Init::Values(v) => dst.copy_from_slice(v),
                Init::Zeros => dst.fill(0.0),
                Init::Uniform { fan_in, offset } => {
                    let bound = 1.0 / (*fan_in as f32).sqrt();
                    for x in dst.iter_mut() {
                        *x = rng.random_range(-bound..bound);
                    }
                    if let Some((range, add)) = offset {
                        for x in &mut dst[range.clone()] {
                            *x += add;
                        }
                    }
                }
            }
        }
        data
    }
}

/// `y = x W + b`: `W` `[in, out]`, `b` `[1, out]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Linear {
    pub inputs: usize,
    pub outputs: usize,
    w: Range<usize>,
    b: Range<usize>,
}

/// What a [`Linear`]'s backward needs: its input (written by the caller) and its
/// output; and the transposed weight the backward multiplies by.
#[derive(Default)]
pub struct LinearCache {
    pub input: Vec<f32>,
    pub output: Vec<f32>,
    t_w: Vec<f32>,
}

impl LinearCache {
    pub fn size(&mut self, layer: &Linear, rows: usize) {
        self.input.resize(rows * layer.inputs, 0.0);
        self.output.resize(rows * layer.outputs, 0.0);
    }
}

impl Linear {
    /// Declares `NAME.w` and `NAME.b`.
    pub fn declare(layout: &mut Layout, name: &str, inputs: usize, outputs: usize, w: Init, b: Init) -> Self {
        Linear {
            inputs,
            outputs,
            w: layout.param(format!("{name}.w"), vec![inputs, outputs], w),
            b: layout.param(format!("{name}.b"), vec![1, outputs], b),
        }
    }

    fn rows(&self, c: &LinearCache) -> usize {
        c.input.len() / self.inputs
    }

    /// `output = input W + b` over the cache's rows.
    pub fn forward(&self, p: &[f32], c: &mut LinearCache) {
        let rows = self.rows(c);
        fill_rows(&mut c.output, &p[self.b.clone()]);
        mm(&mut c.output, &c.input, &p[self.w.clone()], (rows, self.inputs, self.outputs), true);
    }

    /// Adds `input^T dy` and the column sums of `dy` to the gradients `g`; writes
    /// `dy W^T` into `d_input` when asked.
    pub fn backward(&self, p: &[f32], c: &mut LinearCache, dy: &[f32], g: &mut [f32], d_input: Option<&mut [f32]>) {
        let (rows, i, o) = (self.rows(c), self.inputs, self.outputs);
        mm_tn(&mut g[self.w.clone()], &c.input, dy, (i, rows, o), true);
        add_column_sums(&mut g[self.b.clone()], dy);
        if let Some(dx) = d_input {
            transpose(&mut c.t_w, &p[self.w.clone()], i, o);
            mm(dx, dy, &c.t_w, (rows, o, i), false);
        }
    }

    /// Floating-point operations of the forward over `rows` rows (a multiply-add is
    /// two), and of the backward with or without the input's gradient.
    pub fn flops(&self, rows: usize, input_gradient: bool) -> (u64, u64) {
        let product = 2 * (rows * self.inputs * self.outputs) as u64;
        (product, product * (1 + input_gradient as u64))
    }
}

/// The cell of a recurrent layer.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CellKind {
    /// Long short-term memory: gates `i, f, g, o`, state `h` and `c`, one bias.
    #[default]
    Lstm,
    /// Gated recurrent unit: gates `r, z, n`, state `h`, a bias on each product (the
    /// candidate gate scales the recurrent one by `r`).
    Gru,
}

impl CellKind {
    pub const ALL: [CellKind; 2] = [CellKind::Lstm, CellKind::Gru];

    pub fn name(self) -> &'static str {
        match self {
            CellKind::Lstm => "lstm",
            CellKind::Gru => "gru",
        }
    }

    /// Gate blocks of width H in the input and recurrent products.
    pub fn gates(self) -> usize {
        match self {
            CellKind::Lstm => 4,
            CellKind::Gru => 3,
        }
    }

    /// Whether the state has a memory `c` beside `h`.
    pub fn has_memory(self) -> bool {
        self == CellKind::Lstm
    }
}

impl std::fmt::Display for CellKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A recurrent layer: `steps` steps of its cell over the batch, from an input that
/// is either one per step or the same at every step.
#[derive(Clone, Debug, PartialEq)]
pub struct Recurrent {
    pub cell: CellKind,
    pub inputs: usize,
    pub hidden: usize,
    w_ih: Range<usize>,
    w_hh: Range<usize>,
    /// The input product's bias (the LSTM's only bias).
    b_ih: Range<usize>,
    /// The recurrent product's own bias (GRU).
    b_hh: Option<Range<usize>>,
}

/// A recurrent layer's input: `[steps B, in]`, or `[B, in]` fed at every step.
#[derive(Clone, Copy)]
pub enum Input<'a> {
    Steps(&'a [f32]),
    Constant(&'a [f32]),
}

/// A state to start from: `h` and, for an LSTM, `c` (`[B, H]` each).
#[derive(Clone, Copy)]
pub struct State<'a> {
    pub h: &'a [f32],
    pub c: &'a [f32],
}

/// What a [`Recurrent`]'s backward needs, and its scratch.
#[derive(Default)]
pub struct RecurrentCache {
    rows: usize,
    steps: usize,
    hidden: usize,
    /// Whether the last forward's cell has a memory `c`.
    memory: bool,
    /// Per step: the gates, activated by the forward `[steps B, G H]`.
    acts: Vec<f32>,
    /// Per step: the recurrent product with its bias (GRU) `[steps B, G H]`.
    rec: Vec<f32>,
    /// Per step: the memory `c` and `tanh(c)` (LSTM) `[steps B, H]`.
    c: Vec<f32>,
    tc: Vec<f32>,
    /// Per step: the output `h` `[steps B, H]`.
    pub h: Vec<f32>,
    /// Per step: the previous `h` after dropout, as the step read it `[steps B, H]`.
    hin: Vec<f32>,
    /// A constant input's gates `[B, G H]`.
    xg: Vec<f32>,
    zeros: Vec<f32>,
    d_acts: Vec<f32>,
    d_rec: Vec<f32>,
    dh: Vec<f32>,
    direct: Vec<f32>,
    d_xg: Vec<f32>,
    t_w_hh: Vec<f32>,
    t_w_ih: Vec<f32>,
}

impl RecurrentCache {
    /// The last step's `h` and `c`, a state to continue from.
    pub fn last_state(&self) -> State<'_> {
        let bh = self.rows * self.hidden;
        let last = (self.steps - 1) * bh..self.steps * bh;
        let c = if self.memory { &self.c[last.clone()] } else { &self.zeros[..] };
        State { h: &self.h[last], c }
    }
}

impl Recurrent {
    /// Declares `NAME_CELL.w_ih`, `.w_hh` and the biases (`.b` for an LSTM, `.b_ih`
    /// and `.b_hh` for a GRU): uniform in `1/sqrt(fan_in)`, the LSTM's forget gate
    /// bias +1.
    pub fn declare(layout: &mut Layout, name: &str, cell: CellKind, inputs: usize, hidden: usize) -> Self {
        let (g, h) = (cell.gates() * hidden, hidden);
        let name = format!("{name}_{}", cell.name());
        let w_ih = layout.param(format!("{name}.w_ih"), vec![inputs, g], Init::uniform(inputs));
        let w_hh = layout.param(format!("{name}.w_hh"), vec![h, g], Init::uniform(h));
        let (b_ih, b_hh) = match cell {
            CellKind::Lstm => {
                let forget = Init::Uniform { fan_in: h, offset: Some((h..2 * h, 1.0)) };
                (layout.param(format!("{name}.b"), vec![1, g], forget), None)
            }
            CellKind::Gru => (
                layout.param(format!("{name}.b_ih"), vec![1, g], Init::uniform(h)),
                Some(layout.param(format!("{name}.b_hh"), vec![1, g], Init::uniform(h))),
            ),
        };
        Recurrent { cell, inputs, hidden, w_ih, w_hh, b_ih, b_hh }
    }

    fn width(&self) -> usize {
        self.cell.gates() * self.hidden
    }

    /// Runs `steps` steps over `rows` rows from `init` (zeros when `None`), the
    /// previous `h` multiplied by `mask` (`[B, H]`, dropout) where the cell reads it;
    /// every step's `h` is left in `c.h`.
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self,
        p: &[f32],
        input: Input,
        init: Option<State>,
        steps: usize,
        rows: usize,
        mask: Option<&[f32]>,
        c: &mut RecurrentCache,
    ) {
        let (b, h, g) = (rows, self.hidden, self.width());
        let (bh, bg) = (b * h, b * g);
        let lstm = self.cell.has_memory();
        c.rows = rows;
        c.steps = steps;
        c.hidden = h;
        c.memory = lstm;
        for (v, n) in [(&mut c.acts, steps * bg), (&mut c.h, steps * bh), (&mut c.hin, steps * bh), (&mut c.zeros, bh)]
        {
            v.resize(n, 0.0);
        }
        c.zeros.fill(0.0);
        if lstm {
            c.c.resize(steps * bh, 0.0);
            c.tc.resize(steps * bh, 0.0);
        } else {
            c.rec.resize(steps * bg, 0.0);
        }
        let (w_ih, w_hh) = (&p[self.w_ih.clone()], &p[self.w_hh.clone()]);
        match input {
            Input::Steps(x) => {
                fill_rows(&mut c.acts, &p[self.b_ih.clone()]);
                mm(&mut c.acts, x, w_ih, (steps * b, self.inputs, g), true);
            }
            Input::Constant(x) => {
                c.xg.resize(bg, 0.0);
                fill_rows(&mut c.xg, &p[self.b_ih.clone()]);
                mm(&mut c.xg, x, w_ih, (b, self.inputs, g), true);
            }
        }
        for t in 0..steps {
            let acts = &mut c.acts[t * bg..(t + 1) * bg];
            if matches!(input, Input::Constant(_)) {
                acts.copy_from_slice(&c.xg);
            }
            let (before, after) = c.h.split_at_mut(t * bh);
            let h_prev = if t == 0 { init.map(|s| s.h) } else { Some(&before[(t - 1) * bh..]) };
            let hin = &mut c.hin[t * bh..(t + 1) * bh];
            match h_prev {
                Some(hp) => mask_rows(hin, hp, mask),
                None => hin.fill(0.0),
            }
            let h_out = &mut after[..bh];
            if lstm {
                if h_prev.is_some() {
                    mm(acts, hin, w_hh, (b, h, g), true);
                }
                let (done, rest) = c.c.split_at_mut(t * bh);
                let c_prev = match t {
                    0 => init.map_or(&c.zeros[..], |s| s.c),
                    _ => &done[(t - 1) * bh..],
                };
                lstm_step_forward(acts, c_prev, &mut rest[..bh], &mut c.tc[t * bh..(t + 1) * bh], h_out, h);
            } else {
                let rec = &mut c.rec[t * bg..(t + 1) * bg];
                fill_rows(rec, &p[self.b_hh.clone().expect("a GRU has a recurrent bias")]);
                if h_prev.is_some() {
                    mm(rec, hin, w_hh, (b, h, g), true);
                }
                gru_step_forward(acts, rec, hin, h_out, h);
            }
        }
    }

    /// Backward through time after [`Self::forward`]. `dh` (`[steps B, H]`) holds the
    /// gradient of every step's `h` from outside (it is used as scratch); `dc`
    /// (`[B, H]`, LSTM) the gradient of the last `c` on entry and that of the initial
    /// `c` on return. Adds the parameter gradients to `g`; writes the gradient of the
    /// input into `d_input` (its shape) and of the initial `h` into `d_h0`, when asked.
    #[allow(clippy::too_many_arguments)]
    pub fn backward(
        &self,
        p: &[f32],
        input: Input,
        init: Option<State>,
        mask: Option<&[f32]>,
        dh: &mut [f32],
        dc: &mut [f32],
        g: &mut [f32],
        c: &mut RecurrentCache,
        d_input: Option<&mut [f32]>,
        d_h0: Option<&mut [f32]>,
    ) {
        let (b, h, gw, steps) = (c.rows, self.hidden, self.width(), c.steps);
        let (bh, bg) = (b * h, b * gw);
        let lstm = self.cell.has_memory();
        for (v, n) in [(&mut c.d_acts, steps * bg), (&mut c.dh, bh), (&mut c.direct, bh)] {
            v.resize(n, 0.0);
        }
        if !lstm {
            c.d_rec.resize(steps * bg, 0.0);
        }
        transpose(&mut c.t_w_hh, &p[self.w_hh.clone()], h, gw);
        let mut d_h0 = d_h0;
        for t in (0..steps).rev() {
            let d_acts = &mut c.d_acts[t * bg..(t + 1) * bg];
            let dh_t = &dh[t * bh..(t + 1) * bh];
            if lstm {
                let c_prev = match t {
                    0 => init.map_or(&c.zeros[..], |s| s.c),
                    _ => &c.c[(t - 1) * bh..t * bh],
                };
                let (acts, tc) = (&c.acts[t * bg..(t + 1) * bg], &c.tc[t * bh..(t + 1) * bh]);
                lstm_step_backward(acts, c_prev, tc, dh_t, dc, d_acts, h);
            } else {
                let d_rec = &mut c.d_rec[t * bg..(t + 1) * bg];
                let (acts, rec, hin) = (&c.acts[t * bg..(t + 1) * bg], &c.rec[t * bg..(t + 1) * bg], &c.hin[t * bh..]);
                gru_step_backward(acts, rec, &hin[..bh], dh_t, d_acts, d_rec, &mut c.direct, h);
            }
            // The previous h: through the recurrent product (and the GRU's direct path),
            // then its dropout mask.
            let has_prev = t > 0 || init.is_some();
            if !has_prev {
                continue;
            }
            let d_prod = if lstm { &c.d_acts[t * bg..(t + 1) * bg] } else { &c.d_rec[t * bg..(t + 1) * bg] };
            mm(&mut c.dh, d_prod, &c.t_w_hh, (b, gw, h), false);
            if !lstm {
                for (d, x) in c.dh.iter_mut().zip(&c.direct) {
                    *d += x;
                }
            }
            apply_mask(&mut c.dh, mask);
            if t > 0 {
                for (d, x) in dh[(t - 1) * bh..t * bh].iter_mut().zip(&c.dh) {
                    *d += x;
                }
            } else if let Some(d0) = d_h0.take() {
                d0.copy_from_slice(&c.dh);
            }
        }
        let rows = steps * b;
        let d_prod = if lstm { &c.d_acts } else { &c.d_rec };
        mm_tn(&mut g[self.w_hh.clone()], &c.hin, d_prod, (h, rows, gw), true);
        if let Some(b_hh) = &self.b_hh {
            add_column_sums(&mut g[b_hh.clone()], &c.d_rec);
        }
        add_column_sums(&mut g[self.b_ih.clone()], &c.d_acts);
        let w_ih = &p[self.w_ih.clone()];
        let want_dx = d_input.is_some();
        if want_dx {
            transpose(&mut c.t_w_ih, w_ih, self.inputs, gw);
        }
        match input {
            Input::Steps(x) => {
                mm_tn(&mut g[self.w_ih.clone()], x, &c.d_acts, (self.inputs, rows, gw), true);
                if let Some(dx) = d_input {
                    mm(dx, &c.d_acts, &c.t_w_ih, (rows, gw, self.inputs), false);
                }
            }
            Input::Constant(x) => {
                c.d_xg.resize(bg, 0.0);
                c.d_xg.fill(0.0);
                for t in 0..steps {
                    for (a, d) in c.d_xg.iter_mut().zip(&c.d_acts[t * bg..(t + 1) * bg]) {
                        *a += d;
                    }
                }
                mm_tn(&mut g[self.w_ih.clone()], x, &c.d_xg, (self.inputs, b, gw), true);
                if let Some(dx) = d_input {
                    mm(dx, &c.d_xg, &c.t_w_ih, (b, gw, self.inputs), false);
                }
            }
        }
    }

    /// Floating-point operations of the matrix products of `steps` steps over one row
    /// (a multiply-add is two), as the layer runs them: a constant input's gates once,
    /// no recurrent product from a zero state. Forward, then backward with or without
    /// the input's gradient.
    pub fn flops(&self, steps: usize, constant_input: bool, from_state: bool, input_gradient: bool) -> (u64, u64) {
        let (i, h, g) = (self.inputs as u64, self.hidden as u64, self.width() as u64);
        let input_rows = if constant_input { 1 } else { steps as u64 };
        let recurrent_steps = steps as u64 - (!from_state) as u64;
        let input = input_rows * i * g;
        let forward = input + recurrent_steps * h * g;
        // The weights' gradients over every step (a zero state's rows included), the
        // previous h's for every step that had one, and the input's when asked.
        let backward = input + steps as u64 * h * g + recurrent_steps * h * g + input * input_gradient as u64;
        (2 * forward, 2 * backward)
    }
}
