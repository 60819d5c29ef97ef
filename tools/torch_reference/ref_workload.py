#!/usr/bin/env python3
"""Eager PyTorch implementation of the graphop `ref` workload (a measurement aid).

It implements the two timed units of `docs/reference-workload.md` on the same CPU as the Rust
implementation, for a speed comparison:

* ``--unit train``: one GraphOp-WM training step (256 segments of 4 observations and
  3 actions plus 64 paired segments, every loss, one backward pass, gradient clipping at 20,
  one Adam step with lr 3e-4, Polyak update of the target value V-bar with tau = 0.01);
* ``--unit plan``: one MPPI planning call (horizon 3, 6 iterations, 512 samples, 64 elites,
  24 policy samples, temperature 0.5, std clamped to [0.05, 2], terminal value V, discount
  0.99, warm start), in ``torch.no_grad()``.

Eager by default; ``--compile`` hands the whole training step and the whole MPPI call to
torch.compile (inductor, CPU C++ backend). CPU only, float32. Synthetic seeded
data of the right shapes, as the Rust perf workloads use. The dense-layer FLOPs of one
unit are counted the way the Rust crate counts them (``graphop_wm::flops``): every Linear
``2*rows*in*out`` forward; in training the backward is 2x forward for trained weights on a
gradient path, 1x for layers applied with detached weights, 0x for no-grad work.

Usage:
    python3 ref_workload.py --family hopper --unit train --threads 2 --warmup 3 --iters 15 --json
    python3 ref_workload.py --family hopper --unit plan --compile --warmup 3 --iters 15 --json
    python3 ref_workload.py --check [--compile]
"""

import argparse
import json
import math
import statistics
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

# ----------------------------------------------------------------------------------------
# Dense-layer FLOP counter
# ----------------------------------------------------------------------------------------


class FlopCounter:
    """Counts 2*rows*in*out per Linear while active (forward) plus the backward share."""

    def __init__(self):
        self.active = False
        self.no_backward = False
        self.forward = 0.0
        self.backward = 0.0

    def record(self, rows, fan_in, fan_out, detached):
        if not self.active:
            return
        f = 2.0 * rows * fan_in * fan_out
        self.forward += f
        if torch.is_grad_enabled() and not self.no_backward:
            self.backward += (1.0 if detached else 2.0) * f

    def start(self):
        self.active, self.forward, self.backward = True, 0.0, 0.0

    def stop(self):
        self.active = False
        return self.forward + self.backward


FLOPS = FlopCounter()

# ----------------------------------------------------------------------------------------
# Building blocks: Linear and the TD-MPC2 MLP (Linear -> LayerNorm -> Mish, plain output)
# ----------------------------------------------------------------------------------------

INIT_STD = 0.02
MISH_GUARD = 20.0  # above this, tanh(softplus(x)) is 1 in float32 and mish(x) = x


def mish_one_exp(x):
    """mish(x) = x tanh(softplus(x)) with one exponential: x n / (n + 2), n = e^x (e^x + 2).

    tanh(log(1 + e)) = ((1 + e)^2 - 1) / ((1 + e)^2 + 1) = n / (n + 2). The exponent is clamped
    at the guard so that n stays finite (no inf / inf, and no NaN in the unused branch's
    gradient); above the guard the result is x.
    """
    e = torch.exp(torch.clamp(x, max=MISH_GUARD))
    n = e * (e + 2.0)
    return torch.where(x > MISH_GUARD, x, x * n / (n + 2.0))


MISH = {"native": F.mish, "one-exp": mish_one_exp}
mish = mish_one_exp  # set by --mish
MISH_NAME = "one-exp"


class Dense(nn.Linear):
    """nn.Linear with truncated-normal init (std 0.02), zero bias, optional zero weight,
    callable with detached parameters (the detached Q / z_e of the policy loss)."""

    def __init__(self, fan_in, fan_out, zero=False):
        super().__init__(fan_in, fan_out)
        with torch.no_grad():
            if zero:
                self.weight.zero_()
            else:
                nn.init.trunc_normal_(self.weight, std=INIT_STD, a=-2 * INIT_STD, b=2 * INIT_STD)
            self.bias.zero_()

    def forward(self, x, detached=False):
        FLOPS.record(x.shape[0], self.in_features, self.out_features, detached)
        if detached:
            return F.linear(x, self.weight.detach(), self.bias.detach())
        return F.linear(x, self.weight, self.bias)


class MLP(nn.Module):
    """`mlp(in, hidden, out)`: every hidden layer Linear -> LayerNorm -> Mish, plain Linear out."""

    def __init__(self, fan_in, hidden, fan_out, zero_out=False):
        super().__init__()
        layers, norms = [], []
        for h in hidden:
            layers.append(Dense(fan_in, h))
            norms.append(nn.LayerNorm(h))
            fan_in = h
        self.layers = nn.ModuleList(layers)
        self.norms = nn.ModuleList(norms)
        self.out = Dense(fan_in, fan_out, zero=zero_out)

    def forward(self, x, detached=False):
        for lin, ln in zip(self.layers, self.norms):
            x = lin(x, detached)
            if detached:
                x = F.layer_norm(x, ln.normalized_shape, ln.weight.detach(), ln.bias.detach(), ln.eps)
            else:
                x = ln(x)
            x = mish(x)
        return self.out(x, detached)


def simnorm(x, group):
    rows, d = x.shape
    return F.softmax(x.view(rows, d // group, group), dim=-1).view(rows, d)


# ----------------------------------------------------------------------------------------
# Graphs: family topologies and packed batches of G copies
# ----------------------------------------------------------------------------------------


class Family:
    def __init__(self, name, n, root, node_type, edges, actuators):
        self.name, self.n, self.root = name, n, root
        self.node_type, self.edges, self.actuators = node_type, edges, actuators

    @property
    def e(self):
        return len(self.edges)

    @property
    def a(self):
        return len(self.actuators)


FAMILIES = {
    # torso -> thigh -> leg -> foot, every hinge actuated.
    "hopper": Family("hopper", 4, 0, [0, 1, 2, 3], [(0, 1), (1, 2), (2, 3)], [0, 1, 2]),
    # torso with two chains of three (back and front leg), body type = depth in the tree.
    "half_cheetah": Family(
        "half_cheetah", 7, 0, [0, 1, 2, 3, 1, 2, 3],
        [(0, 1), (1, 2), (2, 3), (0, 4), (4, 5), (5, 6)], list(range(6)),
    ),
}


class Packed:
    """G copies of a family packed row-wise: graph g owns node rows g*N.., edge rows g*E..,
    actuator rows g*A..; index tensors for gathers (index_select) and scatters (index_add_)."""

    def __init__(self, fam, graphs, body_types):
        n, e, a = fam.n, fam.e, fam.a
        self.G, self.N, self.E, self.A, self.root = graphs, n, e, a, fam.root
        g = torch.arange(graphs)
        par = torch.tensor([p for p, _ in fam.edges])
        chi = torch.tensor([c for _, c in fam.edges])
        self.edge_parent = (g[:, None] * n + par[None, :]).reshape(-1)
        self.edge_child = (g[:, None] * n + chi[None, :]).reshape(-1)
        self.incident = torch.cat([self.edge_parent, self.edge_child])
        deg = torch.zeros(graphs * n).index_add_(0, self.incident, torch.ones(self.incident.numel()))
        self.inv_degree = (1.0 / deg.clamp(min=1.0)).unsqueeze(1)
        act = torch.tensor(fam.actuators)
        self.actuator_edge = (g[:, None] * e + act[None, :]).reshape(-1)
        self.actuator_parent = self.edge_parent.index_select(0, self.actuator_edge)
        self.actuator_child = self.edge_child.index_select(0, self.actuator_edge)
        self.actuator_graph = g.repeat_interleave(a)
        self.node_type = F.one_hot(torch.tensor(fam.node_type), body_types).float().repeat(graphs, 1)
        # Flat slots of E Diag(w) E^T in the (G, N, N) operator: (p,p), (c,c) get +w, (p,c), (c,p) -w.
        base = (g * n * n)[:, None]
        self.op_slots = torch.cat([
            (base + par * n + par).reshape(-1),
            (base + chi * n + chi).reshape(-1),
            (base + par * n + chi).reshape(-1),
            (base + chi * n + par).reshape(-1),
        ])

    def incident_sum(self, x):
        """Sum over each node's incident edges of edge rows x (G*E, F) -> (G*N, F)."""
        both = torch.cat([x, x])
        return torch.zeros(self.G * self.N, x.shape[1], dtype=x.dtype).index_add_(0, self.incident, both)

    def incident_mean(self, x):
        return self.incident_sum(x) * self.inv_degree

    def edge_features(self, q_qd, actions):
        """[q, q-dot, a] per joint edge; actuator commands (G*A, 1) scattered onto their edges."""
        a_edge = torch.zeros(self.G * self.E, 1, dtype=actions.dtype).index_add_(0, self.actuator_edge, actions)
        return torch.cat([q_qd, a_edge], dim=1)


# ----------------------------------------------------------------------------------------
# The model
# ----------------------------------------------------------------------------------------


class Dims:
    def __init__(self, node_static=12, edge_static=12):
        self.node_dynamic, self.edge_dynamic = 14, 3
        self.node_static, self.edge_static = node_static, edge_static
        self.body_types, self.root_qpos, self.root_qvel = 4, 2, 3

    def obs_dim(self, joints):
        return self.root_qpos + self.root_qvel + 2 * joints


class GraphOpWM(nn.Module):
    """GraphOp-WM at the `ref` sizes (d = 64, hidden 128, small 64, G_psi width 64, r = 2)."""

    def __init__(self, dims, d=64, hidden=128, small=64, morph=64, rank=2, group=8, rounds=2, q_ensemble=2):
        super().__init__()
        self.dims, self.d, self.rank, self.group = dims, d, rank, group
        xv, xe, pv, pe, t = dims.node_dynamic, dims.edge_dynamic, dims.node_static, dims.edge_static, dims.body_types
        self.basis_eps = 1e-6
        self.log_std_min, self.log_std_max = -10.0, 2.0
        # E_phi and b_theta.
        self.encoder = MLP(xv + xe + t, [hidden], d)
        self.basis = MLP(d + xe + t, [hidden], d)
        # G_psi.
        self.m_node = MLP(pv, [morph], morph)
        self.m_edge = MLP(pe, [morph], morph)
        self.m_rounds = nn.ModuleList([MLP(2 * morph, [hidden], morph) for _ in range(rounds)])
        self.head_d = Dense(morph, 1)
        self.head_w = Dense(morph, 1)
        self.head_u = Dense(morph, rank)
        self.head_s = Dense(morph, rank)
        # State gates.
        self.g_d = MLP(d, [small], 1)
        self.g_e = MLP(2 * d + xe, [small], 1)
        self.g_s = MLP(d, [small], rank)
        # Readout.
        self.query = nn.Parameter(nn.init.trunc_normal_(torch.empty(d), std=INIT_STD, a=-2 * INIT_STD, b=2 * INIT_STD))
        self.key = Dense(d, d)
        self.val = Dense(d, d)
        # Heads.
        self.edge_embedding = Dense(2 * d + pe, d)
        self.r_global = MLP(2 * d, [hidden], 1, zero_out=True)
        self.r_node = MLP(d, [small], 1, zero_out=True)
        self.r_act = MLP(d + 1, [small], 1, zero_out=True)
        self.value = MLP(2 * d, [hidden], 1, zero_out=True)
        self.value_target = MLP(2 * d, [hidden], 1, zero_out=True)
        self.value_target.load_state_dict(self.value.state_dict())
        self.value_target.requires_grad_(False)
        self.q_act = nn.ModuleList([Dense(d + 1, d) for _ in range(q_ensemble)])
        self.q_mlp = nn.ModuleList([MLP(3 * d, [hidden], 1, zero_out=True) for _ in range(q_ensemble)])
        self.policy = MLP(4 * d + pe, [hidden], 2)
        self.obs_head = MLP(d, [small], xv)
        self.dec_joint = MLP(2 * d, [small], 2)
        self.dec_root = MLP(d, [small], dims.root_qpos + dims.root_qvel)

    def trained_parameters(self):
        return [p for name, p in self.named_parameters() if not name.startswith("value_target.")]

    # -- encoders ------------------------------------------------------------------------

    def encode(self, topo, node_x, edge_x):
        """Body tokens Z (G*N, d): [x_v, mean of incident edge features, type] -> MLP -> SimNorm."""
        inp = torch.cat([node_x, topo.incident_mean(edge_x), topo.node_type], dim=1)
        return simnorm(self.encoder(inp), self.group)

    def morphology(self, topo, node_p, edge_p):
        """(d_m, w_m, U_m = qr(U~_m), s_m) for every graph."""
        h = self.m_node(node_p)
        he = self.m_edge(edge_p)

        def messages(h):
            return he + 0.5 * (h.index_select(0, topo.edge_parent) + h.index_select(0, topo.edge_child))

        for rnd in self.m_rounds:
            agg = topo.incident_mean(messages(h))
            h = h + rnd(torch.cat([h, agg], dim=1))
        msg = messages(h)
        pooled = h.view(topo.G, topo.N, -1).mean(dim=1)
        u_tilde = self.head_u(h).view(topo.G, topo.N, self.rank)
        u, _ = torch.linalg.qr(u_tilde, mode="reduced")
        return self.head_d(h), self.head_w(msg), u, self.head_s(pooled)

    # -- transition ----------------------------------------------------------------------

    def readout(self, topo, z, detached=False):
        """g = [z_root, h_g] (G, 2d) and h_g (G, d): one learned query over each graph's nodes."""
        G, N, d = topo.G, topo.N, self.d
        k = self.key(z, detached)
        q = self.query.detach() if detached else self.query
        alpha = F.softmax((k @ q).view(G, N) / math.sqrt(d), dim=1)
        v = self.val(z, detached).view(G, N, d)
        h_g = (v * alpha.unsqueeze(2)).sum(dim=1)
        root = z.view(G, N, d)[:, topo.root]
        return torch.cat([root, h_g], dim=1), h_g

    def basis_bar(self, topo, z, edge_x):
        b = self.basis(torch.cat([z, topo.incident_sum(edge_x), topo.node_type], dim=1))
        bg = b.view(topo.G, -1)
        inv = torch.rsqrt(bg.square().mean(dim=1, keepdim=True) + self.basis_eps)
        return (bg * inv).view_as(b)

    def gated_operator(self, topo, z, edge_x, h_g, factors):
        """The dense per-graph A_{m,t} (G, N, N) and the gated (d, w, s)."""
        d_m, w_m, u, s_m = factors
        G, N = topo.G, topo.N
        d_t = d_m * torch.tanh(self.g_d(z))
        e_in = torch.cat([z.index_select(0, topo.edge_parent), z.index_select(0, topo.edge_child), edge_x], dim=1)
        w_t = w_m * torch.tanh(self.g_e(e_in))
        s_t = s_m * torch.tanh(self.g_s(h_g))
        a = torch.diag_embed(1.0 + d_t.view(G, N))
        entries = torch.cat([w_t, w_t, -w_t, -w_t]).view(-1)
        graph = torch.zeros(G * N * N, dtype=z.dtype).index_add_(0, topo.op_slots, entries).view(G, N, N)
        low = torch.bmm(u * s_t.unsqueeze(1), u.transpose(1, 2))
        return a + graph + low, (d_t, w_t, s_t)

    def transition(self, topo, z, edge_x, factors):
        """Z' = Z + A B-bar, with the readout of Z (shared with the heads) and the gated coefficients."""
        g, h_g = self.readout(topo, z)
        b_bar = self.basis_bar(topo, z, edge_x)
        a, coeffs = self.gated_operator(topo, z, edge_x, h_g, factors)
        z_next = z + torch.bmm(a, b_bar.view(topo.G, topo.N, self.d)).view_as(z)
        return z_next, g, coeffs

    # -- heads ---------------------------------------------------------------------------

    def z_e(self, topo, z, p_act, detached=False):
        inp = torch.cat([z.index_select(0, topo.actuator_parent), z.index_select(0, topo.actuator_child), p_act], dim=1)
        return self.edge_embedding(inp, detached)

    def reward(self, topo, g, z, ze, a):
        rg = self.r_global(g)
        rv = self.r_node(z).view(topo.G, topo.N).sum(dim=1, keepdim=True)
        ra = self.r_act(torch.cat([ze, a], dim=1)).view(topo.G, topo.A).sum(dim=1, keepdim=True)
        return rg + rv + ra

    def q(self, k, topo, g, ze, a, detached=False):
        u = self.q_act[k](torch.cat([ze, a], dim=1), detached)
        pooled = u.view(topo.G, topo.A, self.d).mean(dim=1)
        return self.q_mlp[k](torch.cat([g, pooled], dim=1), detached)

    def policy_params(self, topo, z, p_act, g):
        """Pre-tanh (mean, log std) per actuator (G*A, 1) each."""
        inp = torch.cat([
            z.index_select(0, topo.actuator_parent), z.index_select(0, topo.actuator_child),
            p_act, g.index_select(0, topo.actuator_graph),
        ], dim=1)
        out = self.policy(inp)
        mean, raw = out[:, :1], out[:, 1:]
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (torch.tanh(raw) + 1.0)
        return mean, log_std

    def decode(self, topo, z):
        """Gymnasium layout [root qpos, q of each joint, root qvel, q-dot of each joint] (G, od)."""
        G, E = topo.G, topo.E
        j = self.dec_joint(torch.cat([z.index_select(0, topo.edge_parent), z.index_select(0, topo.edge_child)], dim=1))
        r = self.dec_root(z.view(G, topo.N, self.d)[:, topo.root])
        rp = self.dims.root_qpos
        return torch.cat([r[:, :rp], j[:, 0].view(G, E), r[:, rp:], j[:, 1].view(G, E)], dim=1)


class Standardizer:
    """Train-only feature statistics (identity for a fresh model, as in the Rust workload)."""

    def __init__(self, dims, joints):
        od = dims.obs_dim(joints)
        self.stats = {
            "node_features": (torch.zeros(dims.node_dynamic), torch.ones(dims.node_dynamic)),
            "joint_state": (torch.zeros(2), torch.ones(2)),
            "node_static": (torch.zeros(dims.node_static), torch.ones(dims.node_static)),
            "edge_static": (torch.zeros(dims.edge_static), torch.ones(dims.edge_static)),
            "observations": (torch.zeros(od), torch.ones(od)),
        }
        self.inc_scale = torch.ones(od)

    def __call__(self, key, x):
        mean, std = self.stats[key]
        return (x - mean) / std

    def batch(self, b):
        out = dict(b)
        for key in self.stats:
            out[key] = self(key, b[key])
        return out


# ----------------------------------------------------------------------------------------
# Synthetic data
# ----------------------------------------------------------------------------------------


def synthetic_batch(fam, dims, graphs, horizon, gen):
    def u(*shape):
        return torch.rand(*shape, generator=gen) * 2.0 - 1.0

    n, e, a = fam.n, fam.e, fam.a
    return {
        "node_static": u(graphs * n, dims.node_static),
        "edge_static": u(graphs * e, dims.edge_static),
        "node_features": u(horizon + 1, graphs * n, dims.node_dynamic),
        "joint_state": u(horizon + 1, graphs * e, 2),
        "actions": u(horizon, graphs * a, 1),
        "rewards": u(horizon, graphs, 1),
        "terminated": torch.zeros(horizon, graphs, 1),
        "observations": u(horizon + 1, graphs, dims.obs_dim(e)),
    }


# ----------------------------------------------------------------------------------------
# Training step
# ----------------------------------------------------------------------------------------


class LossWeights:
    # The Rust crate's defaults (graphop_wm::config::LossWeights).
    rho, gamma = 0.5, 0.99
    dynamics, observation, decode, decode_absolute = 1.0, 1.0, 1.0, 0.1
    reward, value, q, pair, op = 0.5, 0.1, 0.1, 1.0, 1.0
    op_d, op_w, op_s = 1e-3, 1e-3, 1e-3
    policy, entropy = 1.0, 1e-4


class TrainWorkload:
    def __init__(self, fam, dims, batch=256, paired=64, horizon=3, seed=0, adam="fused"):
        torch.manual_seed(seed)
        self.fam, self.dims, self.H = fam, dims, horizon
        self.model = GraphOpWM(dims)
        self.params = self.model.trained_parameters()
        # Adam's CPU default (foreach=None) is the per-tensor loop; fused=True is PyTorch's
        # fused CPU kernel with the same update (see README).
        adam_kw = {"default": {}, "foreach": {"foreach": True}, "fused": {"fused": True}}[adam]
        self.opt = torch.optim.Adam(self.params, lr=3e-4, **adam_kw)
        self.norm = Standardizer(dims, fam.e)
        gen = torch.Generator().manual_seed(seed + 1)
        self.batch = synthetic_batch(fam, dims, batch, horizon, gen)
        first = synthetic_batch(fam, dims, paired, horizon, gen)
        second = synthetic_batch(fam, dims, paired, horizon, gen)
        second["actions"] = first["actions"].clone()
        self.pairs = (first, second)
        bt = dims.body_types
        self.topo = Packed(fam, batch, bt)
        self.topo_targets = Packed(fam, horizon * batch, bt)  # observations 1..H stacked
        self.topo_pairs = Packed(fam, paired, bt)
        self.topo_pairs_all = Packed(fam, (horizon + 1) * paired, bt)  # observations 0..H stacked
        self.noise = torch.Generator().manual_seed(seed + 2)
        self.q_scale = 1.0  # the Rust perf workload keeps S = 1
        self.tau, self.clip = 0.01, 20.0
        self.last_terms = {}
        self.target_params = list(self.model.value_target.parameters())
        self.value_params = list(self.model.value.parameters())
        self.compiled = None  # set by compile()

    def compile(self, mode=None):
        self.compiled = torch.compile(self._step, dynamic=False, mode=mode)

    def _encode_stacked(self, topo_all, b, first, last):
        """Encodings of observations first..last in one call (no gradient), per step."""
        steps = last + 1 - first
        node_x = b["node_features"][first:last + 1].reshape(-1, self.dims.node_dynamic)
        js = b["joint_state"][first:last + 1].reshape(-1, 2)
        ex = topo_all.edge_features(js, torch.zeros(topo_all.G * topo_all.A, 1))
        return self.model.encode(topo_all, node_x, ex).view(steps, -1, self.model.d)

    def _pair_loss(self, w):
        m, topo, H = self.model, self.topo_pairs, self.H
        p1, p2 = (self.norm.batch(p) for p in self.pairs)
        f1 = m.morphology(topo, p1["node_static"], p1["edge_static"])
        f2 = m.morphology(topo, p2["node_static"], p2["edge_static"])
        with torch.no_grad():
            z1 = self._encode_stacked(self.topo_pairs_all, p1, 0, H)
            z2 = self._encode_stacked(self.topo_pairs_all, p2, 0, H)
        rows = topo.G * topo.N
        total = 0.0
        for t in range(H):
            a = p1["actions"][t]
            ex1 = topo.edge_features(p1["joint_state"][t], a)
            ex2 = topo.edge_features(p2["joint_state"][t], a)
            b_bar = m.basis_bar(topo, z1[t], ex1)  # one basis, from the first morphology
            _, h1 = m.readout(topo, z1[t])
            _, h2 = m.readout(topo, z2[t])
            a1, _ = m.gated_operator(topo, z1[t], ex1, h1, f1)
            a2, _ = m.gated_operator(topo, z2[t], ex2, h2, f2)
            bb = b_bar.view(topo.G, topo.N, m.d)
            d1 = torch.bmm(a1, bb).view(rows, m.d)
            d2 = torch.bmm(a2, bb).view(rows, m.d)
            l1 = (d1 - (z1[t + 1] - z1[t])).square().sum() / rows
            l2 = (d2 - (z2[t + 1] - z2[t])).square().sum() / rows
            total = total + (l1 + l2) / H
        return total

    def loss(self, policy_eps):
        """Total loss and its terms; policy_eps (H+1, G*A, 1) is the policy's standard noise."""
        m, topo, H, w = self.model, self.topo, self.H, LossWeights
        G, N, A = topo.G, topo.N, topo.A
        b = self.norm.batch(self.batch)
        factors = m.morphology(topo, b["node_static"], b["edge_static"])
        p_act = b["edge_static"].index_select(0, topo.actuator_edge)

        # Targets without gradient: encodings of observations 1..H and the TD targets.
        with torch.no_grad():
            z_tar = self._encode_stacked(self.topo_targets, b, 1, H)
            g_tar, _ = m.readout(self.topo_targets, z_tar.reshape(-1, m.d))
            v_bar = m.value_target(g_tar).view(H, G, 1)
            y = b["rewards"] + w.gamma * (1.0 - b["terminated"]) * v_bar

        # The rollout from the only encoding with gradient; L_dyn and L_op.
        js0 = b["joint_state"][0]
        z = m.encode(topo, b["node_features"][0], topo.edge_features(js0, torch.zeros(G * A, 1)))
        latents, readouts = [z], []
        l_dyn, l_op, rho = 0.0, 0.0, 1.0
        for k in range(H):
            ex = topo.edge_features(js0, b["actions"][k])
            z, g, (d_t, w_t, s_t) = m.transition(topo, z, ex, factors)
            readouts.append(g)
            lo = (w.op_d * d_t.square().sum() + w.op_w * w_t.square().sum() + w.op_s * s_t.abs().sum()) / G
            l_op = l_op + lo / H
            l_dyn = l_dyn + rho * (z - z_tar[k]).square().sum() / (G * N)
            latents.append(z)
            rho *= w.rho

        # Reward, V and Q on Z0..H-1.
        l_r, l_v, l_q, rho = 0.0, 0.0, 0.0, 1.0
        edge_emb = []
        nq = len(m.q_mlp)
        for k in range(H):
            zk, g, a = latents[k], readouts[k], b["actions"][k]
            ze = m.z_e(topo, zk, p_act)
            edge_emb.append(ze)
            l_r = l_r + rho / H * F.mse_loss(m.reward(topo, g, zk, ze, a), b["rewards"][k])
            l_v = l_v + rho / H * F.mse_loss(m.value(g), y[k])
            for qi in range(nq):
                l_q = l_q + rho / (H * nq) * F.mse_loss(m.q(qi, topo, g, ze, a), y[k])
            rho *= w.rho

        # Observation anchor and increment-anchored decoder on Z0..H.
        l_obs = 0.0
        decoded = []
        for k, zk in enumerate(latents):
            l_obs = l_obs + F.mse_loss(m.obs_head(zk), b["node_features"][k]) / (H + 1)
            decoded.append(m.decode(topo, zk))
        obs = b["observations"]
        l_dec = 0.0
        for k in range(1, H + 1):
            inv = 1.0 / (k * self.norm.inc_scale)
            r = ((decoded[k] - decoded[0]) - (obs[k] - obs[0])) * inv
            l_dec = l_dec + r.square().mean() / H
        for k in range(H + 1):
            l_dec = l_dec + w.decode_absolute / (H + 1) * F.mse_loss(decoded[k], obs[k])

        # Policy (TD-MPC2 style) on the detached Z0..H, Q and z_e through detached parameters.
        l_pi, rho = 0.0, 1.0
        half_log_2pi = 0.5 * math.log(2.0 * math.pi)
        for k, zk in enumerate(latents):
            zs = zk.detach()
            if k < H:  # the rollout's readout and z_e have the values of the detached ones
                g, ze = readouts[k].detach(), edge_emb[k].detach()
            else:
                g, _ = m.readout(topo, zs, detached=True)
                ze = m.z_e(topo, zs, p_act, detached=True)
            mean, log_std = m.policy_params(topo, zs, p_act, g)
            eps = policy_eps[k]
            a = torch.tanh(mean + eps * log_std.exp())
            logp = (-0.5 * eps.square() - log_std - half_log_2pi).view(G, A).sum(dim=1, keepdim=True)
            q_avg = sum(m.q(qi, topo, g, ze, a, detached=True) for qi in range(nq)) / nq
            per = w.entropy * A * logp - q_avg / self.q_scale
            l_pi = l_pi + rho / (H + 1) * per.mean()
            rho *= w.rho

        l_pair = self._pair_loss(w)
        total = (w.dynamics * l_dyn + w.observation * l_obs + w.decode * l_dec + w.reward * l_r
                 + w.value * l_v + w.q * l_q + w.pair * l_pair + w.op * l_op + w.policy * l_pi)
        terms = {"total": total, "dynamics": l_dyn, "observation": l_obs, "decode": l_dec, "reward": l_r,
                 "value": l_v, "q": l_q, "pair": l_pair, "op": l_op, "policy": l_pi}
        return total, terms

    def _step(self, policy_eps):
        """Loss, backward, clipping, Adam and the Polyak update: the region --compile compiles."""
        self.opt.zero_grad(set_to_none=True)
        total, terms = self.loss(policy_eps)
        terms = {k: v.detach() for k, v in terms.items()}
        total.backward()
        torch.nn.utils.clip_grad_norm_(self.params, self.clip)
        self.opt.step()
        with torch.no_grad():
            torch._foreach_lerp_(self.target_params, self.value_params, self.tau)
        return terms["total"], terms

    def step(self, eager=False):
        """One training step. The noise is drawn outside the compiled region (Dynamo does not
        trace explicit generators); eager=True bypasses the compiled step (the FLOP count)."""
        eps = torch.randn(self.H + 1, self.topo.G * self.topo.A, 1, generator=self.noise)
        fn = self._step if eager or self.compiled is None else self.compiled
        total, self.last_terms = fn(eps)
        return total


# ----------------------------------------------------------------------------------------
# Planning step (MPPI)
# ----------------------------------------------------------------------------------------


class Context:
    """The bound morphology repeated over a batch of candidates (computed once per episode)."""

    def __init__(self, fam, graphs, body_types, factors, p_act):
        self.topo = Packed(fam, graphs, body_types)
        d, w, u, s = factors
        self.factors = (d.repeat(graphs, 1), w.repeat(graphs, 1),
                        u.expand(graphs, -1, -1).contiguous(), s.repeat(graphs, 1))
        self.p_act = p_act.repeat(graphs, 1)


class PlanWorkload:
    def __init__(self, fam, dims, horizon=3, iterations=6, samples=512, elites=64, policy_samples=24,
                 temperature=0.5, min_std=0.05, max_std=2.0, discount=0.99, seed=0):
        torch.manual_seed(seed)
        self.fam, self.dims = fam, dims
        self.H, self.iterations, self.S, self.K, self.P = horizon, iterations, samples, elites, policy_samples
        self.temperature, self.min_std, self.max_std, self.discount = temperature, min_std, max_std, discount
        self.model = GraphOpWM(dims)
        self.model.requires_grad_(False)
        self.norm = Standardizer(dims, fam.e)
        gen = torch.Generator().manual_seed(seed + 1)
        u = lambda *s: torch.rand(*s, generator=gen) * 2.0 - 1.0
        node_p, edge_p = u(fam.n, dims.node_static), u(fam.e, dims.edge_static)
        self.obs_nodes, self.obs_joints = u(fam.n, dims.node_dynamic), u(fam.e, 2)
        self.rng = torch.Generator().manual_seed(seed + 2)
        bt = dims.body_types
        # Episode-level binding, outside the timed call: G_psi and the QR once, repeated contexts.
        with torch.no_grad():
            one = Packed(fam, 1, bt)
            node_p, edge_p = self.norm("node_static", node_p), self.norm("edge_static", edge_p)
            factors = self.model.morphology(one, node_p, edge_p)
            p_act = edge_p.index_select(0, one.actuator_edge)
        self.ctx = {n: Context(fam, n, bt, factors, p_act) for n in (1, policy_samples, samples)}
        # The warm start; zeros on the first call equal the shifted zeros of "no warm start".
        self.warm = torch.zeros(horizon, fam.a)
        self.compiled = None  # set by compile()

    def compile(self, mode=None):
        self.compiled = torch.compile(self._plan, dynamic=False, mode=mode)

    def _step(self, ctx, z, js, a):
        """(r-hat (G,), Z') for actions a (G*A, 1): one readout for transition and reward."""
        m, topo = self.model, ctx.topo
        ex = topo.edge_features(js, a)
        z_next, g, _ = m.transition(topo, z, ex, ctx.factors)
        ze = m.z_e(topo, z, ctx.p_act)
        return m.reward(topo, g, z, ze, a).view(-1), z_next

    @torch.no_grad()
    def plan(self, eager=False):
        """One MPPI call. The noise and the final draw use the explicit generator outside the
        compiled region (Dynamo does not trace explicit generators); eager=True bypasses the
        compiled call (the FLOP count)."""
        H, S, P, A = self.H, self.S, self.P, self.fam.a
        pi_eps = torch.randn(H, P * A, 1, generator=self.rng)
        eps = torch.randn(self.iterations, H, S - P, A, generator=self.rng)
        fn = self._plan if eager or self.compiled is None else self.compiled
        w, first, mean = fn(pi_eps, eps, self.warm)
        chosen = torch.multinomial(w, 1, generator=self.rng)
        self.warm = mean
        return first[chosen[0]].clamp(-1.0, 1.0)

    def _plan(self, pi_eps, eps_all, warm):
        """MPPI from standard noise: (elite weights (K,), first elite actions (K, A), mean (H, A))."""
        m, H, S, P, K = self.model, self.H, self.S, self.P, self.K
        A = self.fam.a
        node_x = self.norm("node_features", self.obs_nodes)
        js = self.norm("joint_state", self.obs_joints)
        c1 = self.ctx[1]
        z0 = m.encode(c1.topo, node_x, c1.topo.edge_features(js, torch.zeros(A, 1)))

        # The policy prior's trajectories, rolled once per call.
        cp = self.ctx[P]
        z, js_p = z0.repeat(P, 1), js.repeat(P, 1)
        pi_actions = []
        for t in range(H):
            g, _ = m.readout(cp.topo, z)
            mean, log_std = m.policy_params(cp.topo, z, cp.p_act, g)
            a = torch.tanh(mean + log_std.exp() * pi_eps[t])
            pi_actions.append(a.clamp(-1.0, 1.0).view(P, A))
            if t + 1 < H:
                _, z = self._step(cp, z, js_p, a)
        pi_actions = torch.stack(pi_actions)  # (H, P, A)

        mean = torch.cat([warm[1:], torch.zeros(1, A)])
        std = torch.full((H, A), self.max_std)
        cs = self.ctx[S]
        z_start, js_s = z0.repeat(S, 1), js.repeat(S, 1)
        for it in range(self.iterations):
            eps = eps_all[it]
            actions = torch.cat([pi_actions, (mean.unsqueeze(1) + std.unsqueeze(1) * eps).clamp(-1.0, 1.0)], dim=1)
            z, value, disc = z_start, torch.zeros(S), 1.0
            for t in range(H):
                r, z = self._step(cs, z, js_s, actions[t].reshape(S * A, 1))
                value = value + disc * r
                disc *= self.discount
            g, _ = m.readout(cs.topo, z)
            value = value + disc * m.value(g).view(S)
            value = torch.where(torch.isnan(value), torch.zeros_like(value), value)
            elite_values, idx = torch.topk(value, K)
            w = torch.exp(self.temperature * (elite_values - elite_values.max()))
            w = w / w.sum()
            elite = actions[:, idx]  # (H, K, A)
            denom = w.sum() + 1e-9
            wk = w.view(1, K, 1)
            mean = (wk * elite).sum(dim=1) / denom
            std = ((wk * (elite - mean.unsqueeze(1)).square()).sum(dim=1) / denom).sqrt()
            std = std.clamp(self.min_std, self.max_std)
        return w, elite[0], mean


# ----------------------------------------------------------------------------------------
# Driver
# ----------------------------------------------------------------------------------------


def make_workload(unit, family, dims, adam="fused"):
    fam = FAMILIES[family]
    if unit == "train":
        return TrainWorkload(fam, dims, adam=adam)
    return PlanWorkload(fam, dims)


def run_unit(w, unit, eager=False):
    return w.step(eager) if unit == "train" else w.plan(eager)


def count_flops(w, unit):
    """FLOPs of one eager call (the counter is Python; the compiled calls never count)."""
    FLOPS.start()
    try:
        run_unit(w, unit, eager=True)
    finally:
        total = FLOPS.stop()
    return total


def check_mish():
    """The one-exponential Mish equals F.mish within 1e-6 relative, with finite gradients."""
    x = torch.cat([torch.linspace(-100.0, 100.0, 200001), torch.tensor([-1e4, -88.0, 0.0, 19.99, 20.01, 1e4])])
    want, got = F.mish(x), mish_one_exp(x)
    rel = ((got - want).abs() / want.abs().clamp(min=1e-30)).max().item()
    assert rel <= 1e-6, f"one-exp Mish differs from F.mish by {rel:.3g} relative"
    xg = x.clone().requires_grad_(True)
    mish_one_exp(xg).sum().backward()
    assert torch.isfinite(xg.grad).all(), "one-exp Mish: non-finite gradient"
    print(f"check mish: one-exp vs F.mish max relative difference {rel:.3g} on [-100, 100] and extremes")


def jittered_train(fam, dims, adam):
    """A tiny training workload whose zero-initialized output layers are jittered (seeded), so
    that every loss and gradient is non-trivial; equal calls give equal workloads."""
    tw = TrainWorkload(fam, dims, batch=6, paired=4, seed=1, adam=adam)
    with torch.no_grad():
        for p in tw.model.parameters():
            p.add_(0.05 * torch.randn(p.shape))
        tw.model.value_target.load_state_dict(tw.model.value.state_dict())
    return tw


def check_train(family, fam, dims, compile_mode, adam):
    """Two steps: finite terms, gradients where they belong, V-bar soft-updated; compiled loss
    equal to the eager loss of an identical workload."""
    tw = jittered_train(fam, dims, adam)
    ref = jittered_train(fam, dims, adam) if compile_mode is not None else None
    if ref is not None:
        tw.compile(compile_mode)
    vt_before = [p.clone() for p in tw.model.value_target.parameters()]
    worst = 0.0
    for _ in range(2):
        loss = tw.step()
        assert torch.isfinite(loss), f"{family}: non-finite total loss {loss}"
        if ref is not None:
            want = ref.step(eager=True)
            rel = abs(loss.item() - want.item()) / abs(want.item())
            worst = max(worst, rel)
            assert rel <= 1e-4, f"{family}: compiled loss {loss.item()} vs eager {want.item()} ({rel:.3g} rel)"
        for name, v in tw.last_terms.items():
            v = torch.as_tensor(v)
            assert v.dim() == 0 and torch.isfinite(v), f"{family}: loss term {name} = {v}"
        assert tw.last_terms["pair"].item() > 0.0, f"{family}: pair loss is zero"
        for name, p in tw.model.named_parameters():
            if not name.startswith("value_target."):
                assert p.grad is not None and torch.isfinite(p.grad).all(), f"{family}: gradient of {name}"
    for name, p in tw.model.value_target.named_parameters():
        assert p.grad is None, f"{family}: V-bar parameter {name} got a gradient"
    moved = any(not torch.equal(a, b) for a, b in zip(vt_before, tw.model.value_target.parameters()))
    assert moved, f"{family}: the soft update did not move V-bar"
    assert tw.opt.defaults.get("fused") == (adam == "fused"), f"{family}: Adam fused flag"
    return tw, loss, worst


def check_operator(family, fam, dims, m):
    """The packed dense operator equals I + Diag(d) + E Diag(w) E^T + U Diag(s) U^T written out
    with the family's oriented incidence matrix, and U is orthonormal per graph."""
    with torch.no_grad():
        G = 3
        topo = Packed(fam, G, dims.body_types)
        u = lambda *s: torch.rand(*s) * 2.0 - 1.0
        factors = m.morphology(topo, u(G * fam.n, dims.node_static), u(G * fam.e, dims.edge_static))
        U = factors[2]
        eye_r = torch.eye(U.shape[2]).expand(G, -1, -1)
        assert torch.allclose(U.transpose(1, 2) @ U, eye_r, atol=1e-5), f"{family}: U is not orthonormal"
        z = simnorm(u(G * fam.n, m.d), m.group)
        ex = u(G * fam.e, dims.edge_dynamic)
        _, h_g = m.readout(topo, z)
        a, (d_t, w_t, s_t) = m.gated_operator(topo, z, ex, h_g, factors)
        inc = torch.zeros(fam.n, fam.e)
        for k, (p, c) in enumerate(fam.edges):
            inc[p, k], inc[c, k] = -1.0, 1.0
        for gi in range(G):
            want = (torch.eye(fam.n) + torch.diag(d_t.view(G, -1)[gi])
                    + inc @ torch.diag(w_t.view(G, -1)[gi]) @ inc.T
                    + U[gi] @ torch.diag(s_t[gi]) @ U[gi].T)
            assert torch.allclose(a[gi], want, atol=1e-5), f"{family}: operator of graph {gi}"


def check_plan(family, fam, dims, adim, compile_mode):
    """Two calls: actions of the right shape in [-1, 1], warm start H x A; a compiled planner's
    mean action sequence is compared with the eager one of an identical workload (printed)."""
    mk = lambda: PlanWorkload(fam, dims, iterations=2, samples=32, elites=8, policy_samples=4, seed=1)
    pw = mk()
    ref = mk() if compile_mode is not None else None
    if ref is not None:
        pw.compile(compile_mode)
    diff = 0.0
    for _ in range(2):
        action = pw.plan()
        assert action.shape == (adim,), f"{family}: action shape {tuple(action.shape)}"
        assert torch.isfinite(action).all() and action.abs().max() <= 1.0, f"{family}: action {action}"
        assert pw.warm.shape == (pw.H, adim), f"{family}: warm start shape {tuple(pw.warm.shape)}"
        if ref is not None:
            ref.plan(eager=True)
            diff = max(diff, (pw.warm - ref.warm).abs().max().item())
    return action, diff


def check(compile_mode=None, adam="fused"):
    """One tiny step of each unit on each family: finite losses, actions of the right shapes;
    with compile_mode, the compiled units against eager copies."""
    check_mish()
    for family, adim in (("hopper", 3), ("half_cheetah", 6)):
        fam = FAMILIES[family]
        dims = Dims()
        tw, loss, rel = check_train(family, fam, dims, compile_mode, adam)
        check_operator(family, fam, dims, tw.model)
        action, diff = check_plan(family, fam, dims, adim, compile_mode)
        line = f"check {family}: train loss {loss.item():.5f}, action {[round(x, 4) for x in action.tolist()]}"
        if compile_mode is not None:
            line += f"; compiled vs eager: loss {rel:.2e} rel, plan mean {diff:.2e} max abs"
        print(line)
    how = "eager"
    if compile_mode is not None:
        graphs, breaks = dynamo_stats()
        how = f"compiled: {graphs} graphs, {breaks} graph breaks in all"
    print(f"check OK ({how}, mish {MISH_NAME})")


def dynamo_stats():
    """(compiled graphs, graph breaks) so far, from Dynamo's counters."""
    from torch._dynamo.utils import counters
    return int(counters["stats"]["unique_graphs"]), int(sum(counters["graph_break"].values()))


def time_unit(w, unit, warmup, iters):
    """(warm-up call times, timed call times) in seconds."""
    def once():
        t0 = time.perf_counter()
        run_unit(w, unit)
        return time.perf_counter() - t0
    warm = [once() for _ in range(warmup)]
    return warm, [once() for _ in range(iters)]


def main(argv=None):
    global mish, MISH_NAME
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--family", choices=sorted(FAMILIES), default="hopper")
    ap.add_argument("--unit", choices=["train", "plan"], default="train")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--iters", type=int, default=15)
    ap.add_argument("--json", action="store_true", help="print one JSON line")
    ap.add_argument("--check", action="store_true", help="run one tiny step of each unit and assert sanity")
    ap.add_argument("--static-dims", default="12,12", metavar="NODE,EDGE",
                    help="static node/edge attribute widths (reference workload: 12,12; the Rust train "
                         "perf workload reads graphop-morph's schema widths 21,16)")
    ap.add_argument("--adam", choices=["fused", "foreach", "default"], default="fused",
                    help="torch.optim.Adam implementation (train unit): fused=True (default), "
                         "foreach=True, or PyTorch's CPU default (the per-tensor loop)")
    ap.add_argument("--mish", choices=sorted(MISH), default="one-exp",
                    help="one-exp: x n / (n + 2) with n = e^x (e^x + 2) (default); native: F.mish")
    ap.add_argument("--compile", action="store_true",
                    help="torch.compile (inductor, CPU C++) the whole training step / MPPI call")
    ap.add_argument("--trace-autograd", action="store_true",
                    help="with --compile: torch._dynamo.config.trace_autograd_ops = True, so that the "
                         "backward pass joins the forward graph (experimental in PyTorch)")
    ap.add_argument("--compile-mode", default=None,
                    help="torch.compile mode (default, reduce-overhead, max-autotune, ...)")
    args = ap.parse_args(argv)

    torch.set_num_threads(args.threads)
    torch.set_default_dtype(torch.float32)
    mish, MISH_NAME = MISH[args.mish], args.mish
    mode = (args.compile_mode or "default") if args.compile else None
    if args.trace_autograd:
        torch._dynamo.config.trace_autograd_ops = True
    if args.check:
        check(mode, args.adam)
        return 0

    ns, es = (int(x) for x in args.static_dims.split(","))
    dims = Dims(node_static=ns, edge_static=es)
    w = make_workload(args.unit, args.family, dims, adam=args.adam)
    flops = count_flops(w, args.unit)  # one eager counted call before the warm-up
    if mode is not None:
        w.compile(mode)
    warmup = max(args.warmup, 2) if mode is not None else args.warmup
    warm, times = time_unit(w, args.unit, warmup, args.iters)
    median = statistics.median(times)
    graphs, breaks = dynamo_stats()
    out = {
        "unit": args.unit,
        "family": args.family,
        "threads": args.threads,
        "torch_version": torch.__version__,
        "compile": mode,
        "trace_autograd": args.trace_autograd,
        "mish": args.mish,
        "adam": args.adam,
        "median_ms": round(median * 1e3, 3),
        "min_ms": round(min(times) * 1e3, 3),
        "flops": flops,
        "gflops": round(flops / median / 1e9, 3),  # achieved GFLOP/s at the median
        # What the warm-up took beyond steady-state calls: compilation (0 when eager).
        "compile_s": round(max(0.0, sum(warm) - len(warm) * median), 3) if mode is not None else 0.0,
        "graphs": graphs,
        "graph_breaks": breaks,
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{args.unit} {args.family}: median {out['median_ms']:.3f} ms, min {out['min_ms']:.3f} ms over "
              f"{args.iters} iterations ({warmup} warm-up), {args.threads} thread(s), "
              f"{flops / 1e9:.3f} GFLOP per call, {out['gflops']:.2f} GFLOP/s, torch {torch.__version__}, "
              f"compile {mode}, mish {args.mish}, adam {args.adam}, compile {out['compile_s']} s, "
              f"{graphs} graph(s), {breaks} graph break(s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
