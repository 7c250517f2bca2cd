"""Teachers: upper-level rules that place each lane's configuration themselves, to make the
learner good across the box (unsupervised environment design), beside the configurator
that shifts it for J minus a cost.

- :class:`DomainRandomization`: every lane's configuration drawn uniformly over
  ``[dr_low, dr_high]`` (the box by default) at every outer step.
- :class:`PLR`: Prioritized Level Replay (Jiang, Grefenstette and Rocktaschel 2021). With
  probability ``replay_prob`` (once the buffer is ``min_fill`` full) the step replays
  configurations from the buffer, drawn from P = (1 - rho) P_S + rho P_C: P_S the rank
  prioritization of the scores with temperature beta, P_C the staleness; otherwise new
  ones are drawn as DR draws them. ``robust=True`` is robust PLR (PLR-perp, Jiang et al.
  2021, "Replay-Guided Adversarial Environment Design"): the learner trains on replayed
  configurations only; new ones are evaluated and scored with no learner update.
- :class:`ACCEL` (Parker-Holder et al. 2022): robust PLR whose replayed configurations are
  then edited (a random shift of at most ``edit_shift`` per dimension, clipped into the
  box), the edits evaluated with no learner update, scored and offered to the buffer.

A teacher's outer step (``trainer.episode.teacher_step``): :meth:`propose` returns configurations and
whether the learner trains on them; the trainer runs evaluation-only proposals (no inner
phase) until a training one, whose inner phase is the step. :meth:`observe` takes the
lower level's scores (``InnerResult.scores``) after each. The replay decision is one draw
per outer step for all lanes (as jaxued and minimax decide per update); a replay draws
each lane's configuration independently, with replacement (as dcd's actors do).
"""

from __future__ import annotations

import torch
from torch import Tensor

from ..guards import check_finite
from .config import TeacherConfig


class LevelBuffer:
    """PLR's buffer of configurations ``[size, d]`` with scores S_i, the best return seen at
    each (MaxMC's R_max) and C_i, the placement count when each was last placed.

    ``clock`` (c) counts placements: every lane of every outer step, replayed or new."""

    def __init__(self, capacity: int, dim: int):
        self.capacity, self.dim = int(capacity), int(dim)
        self.configs = torch.zeros(self.capacity, self.dim, dtype=torch.float64)
        self.scores = torch.zeros(self.capacity, dtype=torch.float64)
        # a free slot's R_max is never read (insert sets it); 0 rather than -inf keeps the
        # buffer finite, as every good checkpoint must be
        self.max_return = torch.zeros(self.capacity, dtype=torch.float64)
        self.last_placed = torch.zeros(self.capacity, dtype=torch.long)
        self.size = 0
        self.clock = 0

    def score_distribution(self, temperature: float) -> Tensor:
        """P_S: h(S_i)^(1/beta) normalized, h = 1 / rank (rank 1 the highest score; tied
        scores share the mean of their ranks, so that a buffer of equal scores is uniform
        rather than peaked on its first entry)."""
        S = self.scores[:self.size]
        above = (S.unsqueeze(0) > S.unsqueeze(1)).sum(1).double()  # entries scored higher
        ties = (S.unsqueeze(0) == S.unsqueeze(1)).sum(1).double()   # itself included
        rank = above + (ties + 1) / 2
        # h^(1/beta) = rank^(-1/beta), formed in logs: beta = 0.1 makes rank^10 large
        logits = -torch.log(rank) / temperature
        return torch.softmax(logits, 0)

    def staleness_distribution(self) -> Tensor:
        """P_C: (c - C_i) / sum_j (c - C_j); uniform when every entry was just placed."""
        stale = (self.clock - self.last_placed[:self.size]).double()
        total = stale.sum()
        if total <= 0:
            return torch.full((self.size,), 1.0 / self.size, dtype=torch.float64)
        return stale / total

    def replay_distribution(self, temperature: float, staleness_coef: float) -> Tensor:
        """P_replay = (1 - rho) P_S + rho P_C over the buffer's entries."""
        rho = float(staleness_coef)
        return (1 - rho) * self.score_distribution(temperature) + \
            rho * self.staleness_distribution()

    def sample(self, n: int, temperature: float, staleness_coef: float,
               generator: torch.Generator) -> Tensor:
        """``n`` entries drawn from :meth:`replay_distribution` with replacement."""
        P = self.replay_distribution(temperature, staleness_coef)
        return torch.multinomial(P, n, replacement=True, generator=generator)

    def update(self, index: Tensor, scores: Tensor, returns: Tensor) -> None:
        """New scores of replayed entries (an entry replayed on several lanes: their mean)
        and their best return."""
        for i in torch.unique(index).tolist():
            at = index == i
            self.scores[i] = scores[at].double().mean()
            self.max_return[i] = torch.maximum(self.max_return[i], returns[at].double().max())

    def insert(self, configs: Tensor, scores: Tensor, returns: Tensor) -> int:
        """Offer new entries: each fills a free slot, or replaces the lowest-scored entry when
        its score is higher. Returns how many entered."""
        entered = 0
        for c, s, r in zip(configs.double(), scores.double(), returns.double(), strict=True):
            if self.size < self.capacity:
                j = self.size
                self.size += 1
            else:
                j = int(torch.argmin(self.scores[:self.size]))
                if not bool(s > self.scores[j]):
                    continue
            self.configs[j], self.scores[j], self.max_return[j] = c, s, r
            self.last_placed[j] = self.clock
            entered += 1
        return entered

    def state_dict(self) -> dict:
        return {"configs": self.configs.clone(), "scores": self.scores.clone(),
                "max_return": self.max_return.clone(), "last_placed": self.last_placed.clone(),
                "size": self.size, "clock": self.clock}

    def load_state_dict(self, state: dict) -> None:
        if state["configs"].shape != self.configs.shape:
            raise ValueError(f"teacher buffer: the checkpoint's holds {list(state['configs'].shape)}, "
                             f"this run's {list(self.configs.shape)} (teacher.capacity, d)")
        for k in ("configs", "scores", "max_return", "last_placed"):
            setattr(self, k, state[k].clone())
        self.size, self.clock = int(state["size"]), int(state["clock"])
        self.max_return[self.size:] = 0.0  # older checkpoints held -inf in free slots


def configuration_score(kind: str, scores: dict, prior_max: Tensor | None = None) -> Tensor:
    """The score of each lane's configuration ``[L]`` from the lower level's
    ``InnerResult.scores``: positive value loss, MaxMC = max(R_max seen before, the best
    return now) - mean V, or learnability p (1 - p) of the success rate p."""
    need = {"positive_value_loss": ("positive_value_loss",),
            "max_mc": ("return_max", "value_mean"), "learnability": ("success_rate",)}[kind]
    missing = [k for k in need if k not in scores]
    if missing:
        raise ValueError(f"teacher.score={kind!r}: the lower level reports no {missing} "
                         f"(it reports {sorted(scores)}; learnability needs a goal task such as "
                         f"sparse Reacher, every score the SAC learner)")
    if kind == "positive_value_loss":
        return scores["positive_value_loss"].double()
    if kind == "max_mc":
        R = scores["return_max"].double()
        if prior_max is not None:
            R = torch.maximum(R, prior_max.double())
        return R - scores["value_mean"].double()
    p = scores["success_rate"].double()
    return p * (1 - p)


class DomainRandomization:
    """Every lane's configuration uniform over ``[low, high]`` at every outer step.

    Args:
        box: the configuration space (``box.ConfigBox``).
        lanes: lanes placed per step.
        cfg: the teachers' config (``dr_low``, ``dr_high``).
        seed: seed of the teacher's own generator (kept in :meth:`state_dict`).
    """

    places = True  # the trainer calls propose/observe, not act
    learns = True  # update() reports the teacher's statistics
    log_prefix = "teacher"

    def __init__(self, box, lanes: int, cfg: TeacherConfig | None = None, seed: int = 0):
        self.box, self.lanes = box, int(lanes)
        self.cfg = cfg or TeacherConfig()
        self.gen = torch.Generator().manual_seed(int(seed))
        low = box.low if self.cfg.dr_low is None else box.check(self.cfg.dr_low, "teacher.dr_low")
        high = box.high if self.cfg.dr_high is None else \
            box.check(self.cfg.dr_high, "teacher.dr_high")
        if bool((torch.as_tensor(high) <= torch.as_tensor(low)).any()):
            raise ValueError(f"teacher.dr_high: must exceed teacher.dr_low in every dimension, "
                             f"got {self.cfg.dr_low} and {self.cfg.dr_high}")
        self.low = torch.as_tensor(low, dtype=torch.float64).reshape(box.dim)
        self.high = torch.as_tensor(high, dtype=torch.float64).reshape(box.dim)
        self.counts = {"train_steps": 0}

    def draw(self, n: int) -> Tensor:
        """``n`` configurations uniform over ``[low, high]``, ``[n, d]``."""
        u = torch.rand(n, self.box.dim, generator=self.gen, dtype=torch.float64)
        return (self.low + u * (self.high - self.low)).float()

    def propose(self, td) -> tuple[Tensor, bool]:
        """``(configs [L, d], train)``: where the lanes go next and whether they train there."""
        self.counts["train_steps"] += 1
        return self.draw(self.lanes), True

    def observe(self, scores: dict) -> None:
        """The lower level's scores (``InnerResult.scores``) at the configurations the last
        :meth:`propose` placed, after their probe or their inner phase."""

    def act(self, td, deterministic: bool = False):
        raise RuntimeError(f"{type(self).__name__} places configurations (propose/observe), "
                           f"it has no shift policy: the trainer steps it with trainer.episode.teacher_step")

    def update(self, batch) -> dict:
        return {k: float(val) for k, val in self.counts.items()}

    def state_dict(self) -> dict:
        return {"gen": self.gen.get_state(), "counts": dict(self.counts)}

    def load_state_dict(self, state: dict) -> None:
        self.gen.set_state(state["gen"])
        self.counts = dict(state["counts"])


class PLR(DomainRandomization):
    """Prioritized Level Replay over configurations; ``robust=True``: robust PLR (see the
    module). New configurations come from :meth:`DomainRandomization.draw`."""

    def __init__(self, box, lanes: int, cfg: TeacherConfig | None = None, seed: int = 0,
                 robust: bool = False):
        super().__init__(box, lanes, cfg, seed)
        self.robust = bool(robust)
        self.buffer = LevelBuffer(self.cfg.capacity, box.dim)
        self.proposal: dict | None = None  # what the last propose placed: "replay" or "new"
        self.counts = {"train_steps": 0, "replay_steps": 0, "new_steps": 0, "eval_only_steps": 0,
                       "inserted": 0}
        self.last_scores: Tensor | None = None

    def can_replay(self) -> bool:
        return self.buffer.size >= max(1, self.cfg.min_fill * self.cfg.capacity)

    def propose(self, td) -> tuple[Tensor, bool]:
        c = self.cfg
        self.buffer.clock += self.lanes
        replay = self.can_replay() and \
            float(torch.rand((), generator=self.gen, dtype=torch.float64)) < c.replay_prob
        if replay:
            idx = self.buffer.sample(self.lanes, c.temperature, c.staleness_coef, self.gen)
            self.buffer.last_placed[idx] = self.buffer.clock
            self.proposal = {"kind": "replay", "index": idx}
            configs, train = self.buffer.configs[idx].float(), True
        else:
            configs = self.draw(self.lanes)
            self.proposal = {"kind": "new", "configs": configs}
            train = not self.robust
        self._count(self.proposal["kind"], train)
        return configs, train

    def _count(self, kind: str, train: bool) -> None:
        self.counts[f"{kind}_steps"] = self.counts.get(f"{kind}_steps", 0) + 1
        self.counts["train_steps" if train else "eval_only_steps"] += 1

    def observe(self, scores: dict) -> None:
        p, self.proposal = self.proposal, None
        if p is None:
            raise RuntimeError("teacher.observe: no proposal is waiting for its scores")
        check_finite("the lower level's scores (teacher.observe)", **scores)
        if p["kind"] == "replay":
            idx = p["index"]
            s = configuration_score(self.cfg.score, scores, self.buffer.max_return[idx])
            self.buffer.update(idx, s, scores.get("return_max", s))
            self.replayed(idx)
        else:
            s = configuration_score(self.cfg.score, scores)
            self.counts["inserted"] += self.buffer.insert(p["configs"], s,
                                                          scores.get("return_max", s))
        self.last_scores = s

    def replayed(self, index: Tensor) -> None:
        """After the learner trained on the buffer's entries ``index`` (ACCEL edits them)."""

    def update(self, batch) -> dict:
        b = self.buffer
        out = {k: float(val) for k, val in self.counts.items()}
        out["buffer_size"] = float(b.size)
        if b.size:
            S = b.scores[:b.size]
            out.update(score_mean=float(S.mean()), score_max=float(S.max()),
                       score_min=float(S.min()),
                       staleness_mean=float((b.clock - b.last_placed[:b.size]).double().mean()))
        return out

    def histograms(self) -> dict[str, Tensor]:
        """The buffer's scores and configurations, for TensorBoard histograms."""
        b = self.buffer
        out = {"buffer_scores": b.scores[:b.size].clone()}
        for i, name in enumerate(self.box.names):
            out[f"buffer_{name}"] = b.configs[:b.size, i].clone()
        return out

    def state_dict(self) -> dict:
        return {**super().state_dict(), "buffer": self.buffer.state_dict(),
                "proposal": self.proposal}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.buffer.load_state_dict(state["buffer"])
        self.proposal = state.get("proposal")


class ACCEL(PLR):
    """Robust PLR with edits (see the module): after a replay, each replayed configuration
    shifted by a uniform draw in [-edit_shift, edit_shift] per dimension and clipped into the
    box; the edits are evaluated with no learner update at the start of the next outer step,
    before its replay decision, and offered to the buffer."""

    def __init__(self, box, lanes: int, cfg: TeacherConfig | None = None, seed: int = 0):
        super().__init__(box, lanes, cfg, seed, robust=True)
        es = self.cfg.edit_shift
        if es is not None and len(es) not in (1, box.dim):
            raise ValueError(f"teacher.edit_shift: needs 1 or {box.dim} entries "
                             f"({list(box.names)}), got {es}")
        self.edit_shift = box.max_shift_vec.double() if es is None else \
            torch.as_tensor(es, dtype=torch.float64).expand(box.dim).clone()
        self.edits: Tensor | None = None
        self.counts["edit_steps"] = 0

    def edit(self, configs: Tensor) -> Tensor:
        """Each configuration shifted by a uniform draw within ``edit_shift``, in the box."""
        u = torch.rand(configs.shape, generator=self.gen, dtype=torch.float64)
        shift = (2 * u - 1) * self.edit_shift
        return self.box.clip(configs.double() + shift).float()

    def replayed(self, index: Tensor) -> None:
        self.edits = self.edit(self.buffer.configs[index])

    def propose(self, td) -> tuple[Tensor, bool]:
        if self.edits is not None:
            configs, self.edits = self.edits, None
            self.buffer.clock += self.lanes
            self.proposal = {"kind": "edit", "configs": configs}
            self._count("edit", False)
            return configs, False
        return super().propose(td)

    def state_dict(self) -> dict:
        return {**super().state_dict(), "edits": self.edits}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.edits = state.get("edits")


TEACHERS = {"domain_randomization": DomainRandomization, "plr": PLR,
            "robust_plr": lambda box, lanes, cfg, seed: PLR(box, lanes, cfg, seed, robust=True),
            "accel": ACCEL}


def make_teacher(kind: str, box, lanes: int, cfg: TeacherConfig, seed: int = 0):
    """The teacher ``kind`` (a key of :data:`TEACHERS`) over ``box`` for ``lanes`` lanes."""
    if kind not in TEACHERS:
        raise ValueError(f"trainer.configurator: not a teacher: {kind!r} (one of {sorted(TEACHERS)})")
    return TEACHERS[kind](box, lanes, cfg, seed)
