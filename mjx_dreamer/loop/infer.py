"""Context inference by the world model's own likelihood (for cRSSM and concat agents).

The agent is not told the context. Every step it filters the observed stream (obs, image,
reward, is_first, previous action) under each of K candidate contexts at once (vmapped),
scores each candidate by the per-step evidence lower bound of what it saw,

    score_k(t) = log p(o_t | h, z, c_k) + log p(r_t | h, z, c_k) - KL(q(z_t | h_t, e_t) || p(z_t | h_t)),

(the negated reconstruction and reward losses and the KL the world model is trained on,
``WorldModel.log_probs``), accumulates it over the episode (forgetting factor ``forget``,
1 = plain sum), and acts with the estimate as its context input. Every candidate chain
uses the same sampling key (common random numbers: the candidates differ by their context,
not by their latent samples). The acting chain is the agent's own (``Agent.act``) fed
with the estimate, so the policy and its keys are those of the given-context evaluation.

Candidates (``candidate_grid``): ``points`` evenly spaced values per context dimension the
agent was trained to vary (its setting: single_0 -> gravity, single_1 -> pole length /
actuator strength, dual -> both), from the smallest to the largest value of the 84-context
evaluation grid in normalised units (so beyond the training range [-1, 1], where
extrapolation is scored); the dimensions fixed in training stay at their default.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from envs.contexts import VARIED
from mjx_dreamer.agent.rssm import RSSMState
from mjx_dreamer.agent.world_model import WorldModel
from mjx_dreamer.loop.rollout import Policy

Array = jax.Array
ESTIMATES = ("mean", "argmax")
RECORD_STEPS = (
    1,
    5,
    10,
    25,
    50,
    100,
    250,
)  # estimates saved after these observed steps


class InferSpec(NamedTuple):
    """Static choices of the inference (hashable: closure constants of the jitted program)."""

    points: int = 11  # candidates per inferred dimension (K = points ** dims)
    forget: float = 1.0  # score_t = forget * score_{t-1} + evidence_t
    estimate: str = "mean"  # mean: posterior-weighted mean; argmax: best candidate
    warmup: int = 0  # act with the default context until this many steps are observed
    record_steps: tuple[int, ...] = RECORD_STEPS
    chunk: int = 0  # candidates filtered at once (0: all K); fewer bound the memory


# A pass over a chunk of candidates holds every env's decoded frame per candidate: with
# the decoder's activations about 6.4 f32 frames per (env, candidate) row at 64 x 64 x 3
# (docs/benchmarks.md section 5). 8 are budgeted, and chunks keep a pass under INFER_BYTES.
INFER_BYTES = 8 << 30
_BYTES_PER_PIXEL = 4 * 8


def check_spec(spec: InferSpec) -> InferSpec:
    """Raise ValueError (one line) on a bad choice; returns spec."""
    if spec.points < 2:
        raise ValueError(f"infer_points must be >= 2, got {spec.points}")
    if not 0.0 < spec.forget <= 1.0:
        raise ValueError(f"infer_forget must be in (0, 1], got {spec.forget}")
    if spec.estimate not in ESTIMATES:
        raise ValueError(f"infer_estimate must be mean|argmax, got {spec.estimate!r}")
    if spec.warmup < 0:
        raise ValueError(f"infer_warmup must be >= 0, got {spec.warmup}")
    if spec.chunk < 0:
        raise ValueError(f"infer_chunk must be >= 0, got {spec.chunk}")
    return spec


def fitting_chunk(rows: int, candidates: int, image_shape: tuple[int, ...]) -> int:
    """Candidates per pass [1, candidates] so that rows envs (all agents) x chunk decoded
    frames of image_shape stay under INFER_BYTES; all of them without images."""
    per_candidate = rows * int(np.prod(image_shape)) * _BYTES_PER_PIXEL
    if not image_shape or per_candidate == 0:
        return candidates
    return int(np.clip(INFER_BYTES // per_candidate, 1, candidates))


def candidate_grid(space, dims: tuple[int, ...], points: int) -> np.ndarray:
    """Normalised candidate contexts [points ** len(dims), C]; other dims at the default."""
    grid = np.asarray(space.normalize(space.grid()[0]))
    default = np.asarray(space.normalize(np.asarray(space.defaults, np.float32)))
    axes = [
        np.linspace(grid[:, d].min(), grid[:, d].max(), points) if d in dims else None
        for d in range(space.dim)
    ]
    mesh = np.meshgrid(
        *[a if a is not None else default[i : i + 1] for i, a in enumerate(axes)],
        indexing="ij",
    )
    return np.stack([m.reshape(-1) for m in mesh], -1).astype(np.float32)


def agent_candidates(space, settings: list[str], points: int) -> np.ndarray:
    """Candidates [G, K, C] of agents trained in `settings`; one K for the whole batch.

    A batch mixing settings uses the union of their dimensions; an agent's fixed dims sit
    at the default, which repeats each of its candidates equally often: the same
    posterior mean and argmax as its own smaller grid.
    """
    bad = [s for s in settings if s not in VARIED]
    if bad:
        raise ValueError(
            f"context=inferred needs agents trained on varied contexts "
            f"(setting single_0|single_1|dual), not {bad[0]!r}"
        )
    union = tuple(sorted({d for s in settings for d in VARIED[s]}))
    full = candidate_grid(space, union, points)
    default = np.asarray(space.normalize(np.asarray(space.defaults, np.float32)))
    out = []
    for s in settings:
        c = full.copy()
        for d in set(union) - set(VARIED[s]):
            c[:, d] = default[d]
        out.append(c)
    return np.stack(out)


# --- pure per-step functions -----------------------------------------------------------


def accumulate(
    score: Array, steps: Array, evidence: Array, is_first: Array, forget: float
) -> tuple[Array, Array]:
    """score [N, K], steps [N] -> after one more step's evidence [N, K]; resets on is_first."""
    keep = (~is_first).astype(score.dtype)
    score = forget * score * keep[:, None] + evidence
    return score, jnp.where(is_first, 0, steps) + 1


def estimate(score: Array, candidates: Array, how: str) -> tuple[Array, Array]:
    """-> (estimate [N, C], weights [N, K]) from scores [N, K] over candidates [K, C]."""
    weights = jax.nn.softmax(
        score, -1
    )  # posterior under a uniform prior over candidates
    if how == "argmax":
        return candidates[jnp.argmax(score, -1)], weights
    return weights @ candidates, weights


# --- the filter over K candidates ----------------------------------------------------


class InferCarry(NamedTuple):
    """Filtering state per env."""

    latent: RSSMState  # [K, N, ...] posterior under each candidate context
    score: Array  # [N, K] accumulated log-likelihood
    steps: Array  # [N] i32 observed steps of the current episode


class Inference(NamedTuple):
    """Record of pure inference functions."""

    init: Callable  # (params, candidates [K, C], n) -> InferCarry
    step: Callable  # (params, candidates, carry, obs, image, reward, is_first, a_prev, key)


def make_inference(wm: WorldModel, spec: InferSpec) -> Inference:
    """Filter-and-score functions for the world model `wm` (params are the agent's wm)."""

    def init(params, candidates: Array, n: int) -> InferCarry:
        K = candidates.shape[0]
        latent = jax.tree.map(
            lambda x: jnp.broadcast_to(x, (K, *x.shape)), wm.initial(params, n)
        )
        return InferCarry(latent, jnp.zeros((n, K)), jnp.zeros((n,), jnp.int32))

    def step(
        params,
        candidates,
        carry: InferCarry,
        obs,
        image,
        reward,
        is_first,
        prev_action,
        key,
    ) -> tuple[InferCarry, Array, Array]:
        """One observed row [N, ...] -> (carry, estimate [N, C], weights [N, K])."""
        N = is_first.shape[0]

        def one(latent, c):
            ctx = jnp.broadcast_to(c, (N, c.shape[-1]))
            # In crssm the encoder ignores the context, so vmap leaves this unbatched.
            emb = wm.embed(params, obs, image, ctx)
            post = wm.obs_step(params, latent, prev_action, emb, is_first, ctx, key)
            lp = wm.log_probs(params, post, ctx, obs, image, reward)
            evidence = sum(v for k, v in lp.items() if k != "kl") - lp["kl"]
            return jax.tree.map(jax.lax.stop_gradient, post), evidence

        K = candidates.shape[0]
        if 0 < spec.chunk < K:  # sequential chunks of candidates, each vmapped
            latent, evidence = jax.lax.map(
                lambda a: one(*a), (carry.latent, candidates), batch_size=spec.chunk
            )
        else:
            latent, evidence = jax.vmap(one)(carry.latent, candidates)  # [K, N, ...]
        score, steps = accumulate(
            carry.score, carry.steps, evidence.T, is_first, spec.forget
        )
        est, weights = estimate(score, candidates, spec.estimate)
        return InferCarry(latent, score, steps), est, weights

    return Inference(init, step)


# --- acting with the estimate, and what the evaluation keeps -------------------------


class EstimateRecord(NamedTuple):
    """Estimates of each env's first episode (normalised units)."""

    at: Array  # [N, S, C] after record_steps[s] observed steps (NaN: episode shorter)
    end: Array  # [N, C] after the last observed row of the episode
    ended: Array  # [N] bool: the first episode's is_last row was observed


class InferredCarry(NamedTuple):
    """Acting state per env when the context is inferred."""

    policy: object  # the agent's PolicyCarry, filtered under the estimates
    infer: InferCarry
    record: EstimateRecord


def make_inferred_policy(
    agent, spec: InferSpec, fallback: Array, deterministic: bool = False
) -> Policy:
    """The agent acting on a context inferred from the episode so far (extra: the
    candidates [K, C]); fallback [C] during warmup. A rollout Policy."""
    inf = make_inference(agent.wm, check_spec(spec))
    S = len(spec.record_steps)
    record_steps = jnp.asarray(spec.record_steps, jnp.int32)

    def init(state, candidates: Array, n: int) -> InferredCarry:
        C = candidates.shape[-1]
        record = EstimateRecord(
            jnp.full((n, S, C), jnp.nan),
            jnp.full((n, C), jnp.nan),
            jnp.zeros((n,), bool),
        )
        return InferredCarry(
            agent.initial_carry(state, n), inf.init(state.wm, candidates, n), record
        )

    def act(state, candidates, carry: InferredCarry, st, key):
        """One env row st (EnvState [N]) -> (carry, action [N, A]); st.context unused."""
        # Its own key stream: agent.act gets `key` exactly as with a given context.
        k_inf = jax.random.fold_in(key, 0x1F)
        icarry, est, _ = inf.step(
            state.wm,
            candidates,
            carry.infer,
            st.obs,
            st.image,
            st.reward,
            st.is_first,
            carry.policy.prev_action,
            k_inf,
        )
        warm = (icarry.steps <= spec.warmup)[:, None]
        ctx = jnp.where(warm, fallback, est)
        pc, action = agent.act(
            state, carry.policy, st.obs, st.image, ctx, st.is_first, key, deterministic
        )
        rec = carry.record
        live = ~rec.ended
        hit = (icarry.steps[:, None] == record_steps[None]) & live[:, None]  # [N, S]
        record = EstimateRecord(
            jnp.where(hit[..., None], est[:, None], rec.at),
            jnp.where(live[:, None], est, rec.end),
            rec.ended | st.is_last,
        )
        return InferredCarry(pc, icarry, record), action

    return Policy(init, act)
