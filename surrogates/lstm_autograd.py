"""The recurrent surrogates' training unroll as one autograd node with a hand-written backward (BPTT).

``RecurrentSurrogate.unroll(engine="autograd")`` is the reference: the model's minute step,
recorded op by op by autograd. For these 16-unit networks the cost of a loss evaluation is the
graph bookkeeping and the element-wise passes over the batch, not the arithmetic.
:class:`TwoLayerUnroll` runs the same arithmetic with far fewer passes:

- forward, per minute and layer: the gate pre-activations by one or two matrix products written
  straight into a preallocated time-major buffer, activated in place, then cell, act(cell) and
  hidden state; no graph is recorded;
- backward, per minute: only what recurs, dh (a matrix product per layer) and dc (the chain rule
  through the cell, one compiled pass on CPU, :mod:`surrogates.lstm_bptt`; torch ops elsewhere);
  the weight gradients are one matrix product each over all minutes at the end.

It covers the three recurrent kinds, both activations and both training modes (teacher forcing,
and PhyLSTM_WF's free run, where each predicted minute's T_b is the next minute's input).
``tests/test_lstm_autograd.py`` checks outputs and gradients against the reference for each.

Notation (time-major: T minutes, B windows, U units; gates in PyTorch's order i, f, g, o):
z1_k = b1 + x_k W_in1 + h1_{k-1} W_rec1 (+ fed_k w_fb), z2_k = b2 + [h1_k, h2_{k-1}] W2,
c_k = f c_{k-1} + i g, h_k = o act(c_k), out_k = h2_k . w_head + b_head, and
T_b_k = fed_k + s out_k (PhyLSTM_WF, fed_k its z-scored previous T_b input) or mean + std out_k.
"""

from __future__ import annotations

import dataclasses

import torch

from surrogates.lstm_bptt import cell_backward


@dataclasses.dataclass(frozen=True)
class UnrollSpec:
    """The constants of one unroll.

    sigmoid: the paper's sigmoid cell activation (else tanh); feedback: PhyLSTM_WF's previous-T_b
    input and increment output; free_run: feed back predictions after minute ``warmup``;
    temp_mean_c, temp_std_k: the T_b z-score; increment_std_k: PhyLSTM_WF's output scale [K];
    compiled_backward: the cell chain rule by the compiled CPU kernel (else torch ops, as on
    other devices).
    """

    sigmoid: bool
    feedback: bool
    free_run: bool
    warmup: int
    temp_mean_c: float
    temp_std_k: float
    increment_std_k: float
    compiled_backward: bool = True

    @property
    def head_scale(self) -> float:
        """d T_b / d out [K]: the increment scale (feedback) or the T_b std."""
        return self.increment_std_k if self.feedback else self.temp_std_k


def _act_grad(y: torch.Tensor, sigmoid: bool) -> torch.Tensor:
    """d act / dx in terms of y = act(x)."""
    return y * (1.0 - y) if sigmoid else 1.0 - y * y


def _forward_cell(gates: torch.Tensor, cell_prev: torch.Tensor, cell_out: torch.Tensor, act_cell_out: torch.Tensor,
                  hidden_out: torch.Tensor, units: int, sigmoid: bool) -> None:
    """Activate the pre-activations in ``gates`` (B, 4U) in place; write cell, act(cell) and hidden state."""
    if sigmoid:
        gates.sigmoid_()
    else:
        cell_input = gates[:, 2 * units:3 * units].clone()
        gates.sigmoid_()
        torch.tanh(cell_input, out=gates[:, 2 * units:3 * units])
    i, f, g, o = gates.split(units, dim=1)
    torch.addcmul(f * cell_prev, i, g, out=cell_out)
    (torch.sigmoid if sigmoid else torch.tanh)(cell_out, out=act_cell_out)
    torch.mul(o, act_cell_out, out=hidden_out)


def _cell_backward_torch(grad_z: torch.Tensor, gates: torch.Tensor, act_cell: torch.Tensor, cell_prev: torch.Tensor,
                         dh: torch.Tensor, dc_next: torch.Tensor, sigmoid: bool) -> None:
    """:func:`surrogates.lstm_bptt.cell_backward` in torch ops (any device), the same contract."""
    units = dh.shape[1]
    i, f, g, o = gates.split(units, dim=1)
    dc = torch.addcmul(dc_next, dh, o * _act_grad(act_cell, sigmoid))
    grad_i, grad_f, grad_g, grad_o = grad_z.split(units, dim=1)
    torch.mul(dc, g, out=grad_i)
    torch.mul(dc, cell_prev, out=grad_f)
    torch.mul(dc, i, out=grad_g)
    torch.mul(dh, act_cell, out=grad_o)
    gate_grad = torch.addcmul(gates, gates, gates, value=-1.0)  # sigmoid' = s (1 - s)
    if not sigmoid:
        torch.addcmul(torch.ones_like(g), g, g, value=-1.0, out=gate_grad[:, 2 * units:3 * units])
    grad_z.mul_(gate_grad)
    torch.mul(dc, f, out=dc_next)


class _Layer:
    """One layer's saved forward buffers and its dz buffer, as tensors and (compiled path) numpy views."""

    def __init__(self, gates: torch.Tensor, act_cell: torch.Tensor, cells: torch.Tensor, compiled: bool) -> None:
        self.gates, self.act_cell, self.cells = gates, act_cell, cells
        self.grad_z = torch.empty_like(gates)
        self.batch, self.units = act_cell.shape[1:]
        self.dc_next = act_cell.new_zeros(self.batch, self.units)
        self.compiled = compiled
        if compiled:
            self.arrays = tuple(t.numpy() for t in (gates, act_cell, cells, self.grad_z))
            self.dc_next_array = self.dc_next.numpy()

    def backward_step(self, k: int, dh: torch.Tensor, sigmoid: bool) -> torch.Tensor:
        """dz of minute k (from dh, and dc of minute k + 1 kept in ``dc_next``); returns it."""
        if self.compiled:
            gates, act_cell, cells, grad_z = self.arrays
            cell_backward(grad_z[k], gates[k], act_cell[k], cells[k], dh.numpy(), self.dc_next_array, sigmoid)
        else:
            _cell_backward_torch(self.grad_z[k], self.gates[k], self.act_cell[k], self.cells[k], dh, self.dc_next,
                                 sigmoid)
        return self.grad_z[k]


class TwoLayerUnroll(torch.autograd.Function):
    """Two stacked LSTM layers and a linear head over a window, as one autograd node.

    forward(x (T, B, F) z-scored features, W_in1 (F [+1], 4U), b1 (4U,), W_rec1 (U, 4U),
    W2 (2U, 4U), b2 (4U,), w_head (U,), b_head (1,), measured_prev (T, B), spec) -> T_b (T, B) [°C]
    of every minute. With feedback the last row of W_in1 weighs the previous T_b, and
    ``measured_prev`` (the measured T_b before each minute) is that input under teacher forcing
    and during the warm-up.
    """

    @staticmethod
    def forward(ctx, features: torch.Tensor, weight_in1: torch.Tensor, bias1: torch.Tensor,  # noqa: D102
                weight_rec1: torch.Tensor, weight2: torch.Tensor, bias2: torch.Tensor, head_weight: torch.Tensor,
                head_bias: torch.Tensor, measured_prev: torch.Tensor, spec: UnrollSpec) -> torch.Tensor:
        n_minutes, batch, n_features = features.shape
        units = weight_rec1.shape[0]
        new = features.new_empty
        # gates hold the pre-activations, then (in place) the activations
        gates1, gates2 = new(n_minutes, batch, 4 * units), new(n_minutes, batch, 4 * units)
        # index k + 1 holds minute k; index 0 is the zero start state
        cells1, cells2, hidden1, hidden2 = (new(n_minutes + 1, batch, units) for _ in range(4))
        for start_state in (cells1, cells2, hidden1, hidden2):
            start_state[0].zero_()
        act1, act2 = new(n_minutes, batch, units), new(n_minutes, batch, units)
        temps, fed = new(n_minutes, batch), new(n_minutes, batch)
        weight_x, weight_fb = weight_in1[:n_features], weight_in1[n_features:]
        weight2_in, weight2_rec = weight2[:units], weight2[units:]
        # the input projection of every minute at once, into the gate buffer
        torch.addmm(bias1, features.reshape(-1, n_features), weight_x, out=gates1.view(-1, 4 * units))
        for k in range(n_minutes):
            gates1[k].addmm_(hidden1[k], weight_rec1)
            if spec.feedback:
                fed[k] = temps[k - 1] if (spec.free_run and k > spec.warmup) else measured_prev[k]
                gates1[k].addr_((fed[k] - spec.temp_mean_c) / spec.temp_std_k, weight_fb[0])
            _forward_cell(gates1[k], cells1[k], cells1[k + 1], act1[k], hidden1[k + 1], units, spec.sigmoid)
            torch.addmm(bias2, hidden1[k + 1], weight2_in, out=gates2[k])
            gates2[k].addmm_(hidden2[k], weight2_rec)
            _forward_cell(gates2[k], cells2[k], cells2[k + 1], act2[k], hidden2[k + 1], units, spec.sigmoid)
            out = torch.addmv(head_bias, hidden2[k + 1], head_weight)
            if spec.feedback:
                torch.add(fed[k], out, alpha=spec.head_scale, out=temps[k])
            else:
                torch.add(out * spec.head_scale, spec.temp_mean_c, out=temps[k])
        ctx.spec = spec
        ctx.save_for_backward(features, weight_in1, weight_rec1, weight2, head_weight, gates1, gates2, cells1, cells2,
                              act1, act2, hidden1, hidden2, fed)
        return temps

    @staticmethod
    def backward(ctx, grad_temps: torch.Tensor):  # noqa: D102
        spec: UnrollSpec = ctx.spec
        (features, weight_in1, weight_rec1, weight2, head_weight, gates1, gates2, cells1, cells2, act1, act2, hidden1,
         hidden2, fed) = ctx.saved_tensors
        n_minutes, batch, n_features = features.shape
        units = weight_rec1.shape[0]
        compiled = spec.compiled_backward and grad_temps.device.type == "cpu"
        layer1, layer2 = _Layer(gates1, act1, cells1, compiled), _Layer(gates2, act2, cells2, compiled)
        weight2_t, weight_rec1_t, weight_fb = weight2.t(), weight_rec1.t(), weight_in1[n_features:].reshape(-1)
        grad_out = grad_temps * spec.head_scale  # d loss / d out_k
        dh1_next = dh2_next = grad_temps.new_zeros(batch, units)
        for k in range(n_minutes - 1, -1, -1):
            dz2 = layer2.backward_step(k, torch.addr(dh2_next, grad_out[k], head_weight), spec.sigmoid)
            # one product gives layer 2's input gradient (dh1) and its recurrent one (dh2 of minute k - 1)
            dh1, dh2_next = (dz2 @ weight2_t).split(units, dim=1)
            dz1 = layer1.backward_step(k, dh1 + dh1_next, spec.sigmoid)
            dh1_next = dz1 @ weight_rec1_t
            if spec.feedback and spec.free_run and k > spec.warmup:
                # T_b_{k-1} was minute k's fed-back input: T_b_k = fed_k + s out_k and z1_k's feedback term
                grad_fed = grad_out[k] / spec.head_scale + (dz1 @ weight_fb) / spec.temp_std_k
                grad_out[k - 1].add_(grad_fed, alpha=spec.head_scale)
        flat_z1, flat_z2 = layer1.grad_z.view(-1, 4 * units), layer2.grad_z.view(-1, 4 * units)
        grad_weight_in1 = features.reshape(-1, n_features).t() @ flat_z1
        if spec.feedback:
            fed_z = (fed.reshape(1, -1) - spec.temp_mean_c) / spec.temp_std_k
            grad_weight_in1 = torch.cat([grad_weight_in1, fed_z @ flat_z1])
        grad_weight_rec1 = hidden1[:-1].reshape(-1, units).t() @ flat_z1
        grad_weight2 = torch.cat([hidden1[1:].reshape(-1, units).t() @ flat_z2,
                                  hidden2[:-1].reshape(-1, units).t() @ flat_z2])
        grad_features = layer1.grad_z @ weight_in1[:n_features].t() if ctx.needs_input_grad[0] else None
        grad_head_weight = grad_out.reshape(-1) @ hidden2[1:].reshape(-1, units)
        return (grad_features, grad_weight_in1, flat_z1.sum(0), grad_weight_rec1, grad_weight2, flat_z2.sum(0),
                grad_head_weight, grad_out.sum().reshape(1), None, None)
