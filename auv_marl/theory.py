"""Theorem 1's sufficient conditions for leader-following consensus, evaluated numerically.

The paper (Sun & Lin 2025, Section 3.2) proves consensus under the IET protocol if

(1) Phi > 0, which the paper writes as a bound on lambda_min(K + K^T), and
(2) Delta = r (omega - tau) - gamma (T - omega) > 0, with r and gamma satisfying
    -a_1 + r + a_2 exp(r tau) <= 0 and a_3 - gamma + a_2 <= 0.

The extracted text is garbled; this module uses the quantities as its proof
defines them, with the free constants nu_1, nu_2, nu_3 > 0 of its Young
inequalities searched on a grid (the theorem holds if some choice satisfies
both conditions). With Kg = L + C (n x n), the control gain K = diag(k) and the
coupling of (27) written as the 5n x 5n matrix Kc = Kg (x) K:

- trigger (28) and Young: ||e||^2 <= theta_1 ||xi||^2 + theta_2 exp(-sigma t), with
  mu = lambda_max(Kg^T Kg), theta_1 = (mu + mu^2 / nu_1) / (1 / beta_1 - nu_1 - mu) and
  theta_2 = beta_2 / (1 - nu_1 beta_1 - beta_1 mu)   (needs 1 / beta_1 > nu_1 + mu);
- rho = 2 (theta_1 + nu_2) ||Kc|| + 1 + nu_3;
- S = Kc + Kc^T; Phi = diag(S - 2 (rho - 1) I, S - 2 rho I), so (1) is
  lambda_min(S) > 2 rho (the paper: "By condition (1), we can gain Phi > 0");
- P = [[S, I], [I, I]] (the Lyapunov matrix, V = xi^T P xi / 2);
- rho_f = max(alpha_f^2, beta_f^2) (Assumption 2's Lipschitz constants);
- on windows: a_1 = lambda_min(Phi) / lambda_max(P), a_2 = 2 rho_f / (nu_3 lambda_min(P));
- off windows (u = 0, x' = v): V' <= xi^T Q xi + (rho_f / nu_3) |xi(t - tau)|^2 with
  Q = [[nu_3 I, S], [0, (1 + nu_3) I]], so a_3 = 2 lambda_max(sym Q) / lambda_min(P)
  (the extracted a_3 = 2 nu_3 (1 + nu_3) / lambda_min(P) has lost the S block: without
  it, a drifting off-window could not grow V, which it does);
- r = the largest r >= 0 with r + a_2 exp(r tau) <= a_1; gamma = a_3 + a_2.

These conditions are sufficient and conservative: the simulation is the ground
truth, and ``docs/reproduction.md`` compares the two.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from auv_marl.config import EnvConfig
from auv_marl.policies.nominal import PAPER_GAIN
from auv_marl.topology import build_graph

__all__ = ["PAPER_GAIN", "StabilityReport", "check_stability", "evaluate"]

_NU_GRID = np.logspace(-6, 1, 22)


@dataclass(frozen=True)
class StabilityReport:
    """Theorem 1 evaluated for one configuration (see the module docstring).

    Attributes:
        condition_1: Phi > 0 (lambda_min(S) > 2 rho) for the reported constants.
        condition_2: Delta > 0 (with r > 0) for the reported constants.
        quantities: every quantity by name (nu_1, nu_2, nu_3, mu, theta_1, theta_2,
            norm_Kc, lambda_min_S, rho, lambda_min_Phi, lambda_min_P, lambda_max_P,
            rho_f, a_1, a_2, a_3, r, gamma, Delta, tau, omega, T).
    """

    condition_1: bool
    condition_2: bool
    quantities: dict[str, float]

    @property
    def verdict(self) -> bool:
        """Both sufficient conditions hold: consensus is guaranteed."""
        return self.condition_1 and self.condition_2

    def reasons(self) -> list[str]:
        """Why a condition fails, in words, with what would change it (empty if both hold)."""
        q = self.quantities
        why: list[str] = []
        if math.isinf(q["theta_1"]):
            why.append(
                f"the trigger's beta_1 is too large for this graph: the bound of ||e|| needs "
                f"1 / beta_1 > nu_1 + mu = {q['nu_1'] + q['mu']:.4g} (mu = lambda_max(Kg^T Kg)"
                f" = {q['mu']:.4g}), so beta_1 < {1.0 / (q['nu_1'] + q['mu']):.4g}"
            )
        if q["lambda_min_P"] <= 0:
            why.append(
                f"V = xi^T P xi / 2 is not a Lyapunov function: P = [[S, I], [I, I]] is "
                f"positive definite only if every eigenvalue of S = Kc + Kc^T exceeds 1, and "
                f"the smallest is {q['lambda_min_S']:.4g} (lambda_min(P) = "
                f"{q['lambda_min_P']:.4g})"
            )
        if not self.condition_1:
            text = (
                f"condition (1) fails: lambda_min(S) = {q['lambda_min_S']:.4g} must exceed "
                f"2 rho = {2 * q['rho']:.4g}, and rho = 2 (theta_1 + nu_2) ||Kc|| + 1 + nu_3 "
                "is at least 1, so the coupling (L + C) (x) K is too weak in its weakest "
                "direction"
            )
            # scaling K by c scales S and Kc by c: c lambda_min(S) > 2 (2 (theta_1 + nu_2)
            # c ||Kc|| + 1 + nu_3) once lambda_min(S) outgrows the ||Kc|| term
            room = q["lambda_min_S"] - 4.0 * (q["theta_1"] + q["nu_2"]) * q["norm_Kc"]
            if room > 0 and math.isfinite(room):
                factor = 2.0 * (1.0 + q["nu_3"]) / room
                shown = _round_up(factor)  # the printed factor must suffice itself
                text += (
                    f"; a gain K scaled by {shown:.3g} or more would satisfy it (condition "
                    "(2) is then still to be met)"
                )
            else:
                text += (
                    "; no scale of the gain K satisfies it with these constants, since the "
                    "trigger's error bound grows with the coupling as fast as the coupling "
                    "itself (a smaller beta_1 shrinks theta_1)"
                )
            why.append(text)
            why.append(
                "a_1, a_2, a_3, r, gamma and Delta are defined only once (1) holds and P > 0: "
                "they are left out (n/a), and condition (2) cannot hold"
            )
        elif not self.condition_2:
            if math.isnan(q["r"]) or q["r"] <= 0:
                why.append(
                    f"condition (2) fails: no decay rate r > 0 satisfies r + a_2 exp(r tau) <= "
                    f"a_1, since the delayed term a_2 = {q['a_2']:.4g} is not below the "
                    f"on-window decay a_1 = {q['a_1']:.4g}"
                )
            else:
                decay = q["r"] * (q["omega"] - q["tau"])
                growth = q["gamma"] * (q["T"] - q["omega"])
                needed = (q["r"] * q["tau"] + q["gamma"] * q["T"]) / (q["r"] + q["gamma"])
                change = (
                    f"with these r and gamma a window omega > {needed:.4g} s of the period "
                    f"T = {q['T']:.4g} s would satisfy it"
                    if needed < 0.99 * q["T"]
                    else f"with these r and gamma only a window of {needed / q['T']:.2%} or "
                    "more of the period satisfies it: communication would have to be "
                    "effectively continuous"
                )
                why.append(
                    f"condition (2) fails: the decay inside a window, r (omega - tau) = "
                    f"{decay:.4g}, is smaller than the growth outside it, gamma (T - omega) = "
                    f"{growth:.4g}; {change}"
                )
        return why

    def describe(self) -> str:
        q = self.quantities
        lines = [
            f"{name:<14} {value: .6g}" if math.isfinite(value) else f"{name:<14}  n/a"
            for name, value in q.items()
        ]
        lines.append(
            f"condition (1), lambda_min(S) = {q['lambda_min_S']:.4g} > 2 rho = "
            f"{2 * q['rho']:.4g}: {'holds' if self.condition_1 else 'fails'}"
        )
        delta = f"{q['Delta']:.4g}" if math.isfinite(q["Delta"]) else "n/a"
        lines.append(
            f"condition (2), Delta = r (omega - tau) - gamma (T - omega) = {delta} > 0: "
            f"{'holds' if self.condition_2 else 'fails'}"
        )
        lines += [f"why: {reason}" for reason in self.reasons()]
        lines.append(
            "verdict: consensus guaranteed by Theorem 1"
            if self.verdict
            else "verdict: Theorem 1 does not guarantee consensus (its conditions are "
            "sufficient, not necessary: see the simulation)"
        )
        return "\n".join(lines)


def _round_up(value: float, digits: int = 3) -> float:
    """``value`` rounded up at ``digits`` significant digits (a bound that still holds)."""
    scale = 10.0 ** (digits - 1 - math.floor(math.log10(abs(value))))
    return math.ceil(value * scale) / scale


def _coupling(Kg: np.ndarray, gain: tuple[float, ...] | np.ndarray) -> tuple[float, np.ndarray]:
    """||Kc||_2 and the eigenvalues of S = Kc + Kc^T, Kc = Kg (x) diag(gain)."""
    Kc = np.kron(Kg, np.diag(np.asarray(gain, dtype=float)))
    return float(np.linalg.norm(Kc, 2)), np.linalg.eigvalsh(Kc + Kc.T)


def _largest_rate(a_1: float, a_2: float, tau: float) -> float:
    """The largest r >= 0 with r + a_2 exp(r tau) <= a_1 (nan if none)."""
    if a_2 > a_1:
        return math.nan
    low, high = 0.0, a_1
    for _ in range(200):  # the left side is increasing in r: bisection
        mid = 0.5 * (low + high)
        if mid + a_2 * math.exp(mid * tau) <= a_1:
            low = mid
        else:
            high = mid
    return low


def evaluate(
    Kg: np.ndarray,
    gain: tuple[float, ...] | np.ndarray,
    beta1: float,
    beta2: float,
    lipschitz: tuple[float, float],
    tau: float,
    omega: float,
    T: float,
    nu: tuple[float, float, float],
    coupling: tuple[float, np.ndarray] | None = None,
) -> StabilityReport:
    """Theorem 1's quantities for given free constants nu = (nu_1, nu_2, nu_3).

    Args:
        Kg: (n, n) L + C.  gain: the diagonal of K (5,).
        beta1, beta2: the trigger's (28) constants (beta_2 as summed over the followers).
        lipschitz: (alpha_f, beta_f) of Assumption 2.
        tau, omega, T: delay, window and period, s.
        coupling: (||Kc||_2, eigenvalues of S), if already computed for Kg and gain.
    """
    Kg = np.asarray(Kg, dtype=float)
    nu_1, nu_2, nu_3 = (float(v) for v in nu)
    if min(nu_1, nu_2, nu_3) <= 0:
        raise ValueError(f"nu = {nu!r} is invalid: expected three values > 0")
    mu = float(np.linalg.eigvalsh(Kg.T @ Kg).max())
    margin = 1.0 / beta1 - nu_1 - mu if beta1 > 0 else math.inf
    if margin <= 0:
        theta_1 = theta_2 = math.inf
    elif beta1 > 0:
        theta_1 = (mu + mu * mu / nu_1) / margin
        theta_2 = beta2 / (1.0 - nu_1 * beta1 - beta1 * mu)
    else:
        theta_1, theta_2 = 0.0, beta2
    norm_Kc, s_eigen = _coupling(Kg, gain) if coupling is None else coupling
    lambda_min_S = float(s_eigen.min())
    rho = 2.0 * (theta_1 + nu_2) * norm_Kc + 1.0 + nu_3
    lambda_min_Phi = lambda_min_S - 2.0 * rho  # the smaller of Phi's two blocks
    # P = [[S, I], [I, I]] and sym Q = [[nu_3 I, S / 2], [S / 2, (1 + nu_3) I]] are
    # diagonalised with S: per eigenvalue s of S, the 2 x 2 blocks [[s, 1], [1, 1]] and
    # [[nu_3, s / 2], [s / 2, 1 + nu_3]]
    root = np.sqrt(((s_eigen - 1.0) / 2.0) ** 2 + 1.0)
    lambda_min_P = float(((s_eigen + 1.0) / 2.0 - root).min())
    lambda_max_P = float(((s_eigen + 1.0) / 2.0 + root).max())
    lambda_max_Q = nu_3 + 0.5 + 0.5 * float(np.sqrt(1.0 + s_eigen**2).max())
    alpha_f, beta_f = lipschitz
    rho_f = max(alpha_f**2, beta_f**2)
    if lambda_min_P > 0 and lambda_min_Phi > 0:
        a_1 = lambda_min_Phi / lambda_max_P
        a_2 = 2.0 * rho_f / (nu_3 * lambda_min_P)
        a_3 = 2.0 * lambda_max_Q / lambda_min_P
        r = _largest_rate(a_1, a_2, tau)
        gamma = a_3 + a_2
        delta = r * (omega - tau) - gamma * (T - omega) if not math.isnan(r) else -math.inf
    else:
        a_1 = a_2 = a_3 = r = gamma = math.nan
        delta = -math.inf
    quantities = {
        "nu_1": nu_1,
        "nu_2": nu_2,
        "nu_3": nu_3,
        "mu": mu,
        "theta_1": theta_1,
        "theta_2": theta_2,
        "norm_Kc": norm_Kc,
        "lambda_min_S": lambda_min_S,
        "rho": rho,
        "lambda_min_Phi": lambda_min_Phi,
        "lambda_min_P": lambda_min_P,
        "lambda_max_P": lambda_max_P,
        "rho_f": rho_f,
        "a_1": a_1,
        "a_2": a_2,
        "a_3": a_3,
        "r": r,
        "gamma": gamma,
        "Delta": delta,
        "tau": tau,
        "omega": omega,
        "T": T,
    }
    condition_1 = lambda_min_Phi > 0 and lambda_min_P > 0
    condition_2 = condition_1 and not math.isnan(r) and r > 0 and delta > 0
    return StabilityReport(condition_1, bool(condition_2), quantities)


def check_stability(
    config: EnvConfig, gain: tuple[float, ...] = PAPER_GAIN, nu_grid: np.ndarray = _NU_GRID
) -> StabilityReport:
    """Theorem 1 for a configuration, with the best free constants found on ``nu_grid``.

    "Best": among the choices satisfying condition (1), the largest Delta; if none
    does, the largest lambda_min(Phi) (the closest to satisfying it).
    """
    graph = build_graph(config.topology, config.n_agents)
    Kg = graph.laplacian + np.diag(graph.pinning)
    comms, dyn = config.comms, config.dynamics
    divisor = float(comms.threshold_divisor or config.n_agents)
    args = (
        Kg,
        gain,
        comms.beta1,
        comms.beta2 * config.n_agents / divisor,
        dyn.lipschitz,
        dyn.delay,
        comms.window,
        comms.period,
    )
    coupling = _coupling(Kg, gain)
    best: StabilityReport | None = None
    for nu_1 in nu_grid:
        for nu_2 in nu_grid:
            for nu_3 in nu_grid:
                report = evaluate(*args, nu=(nu_1, nu_2, nu_3), coupling=coupling)
                if best is None or _better(report, best):
                    best = report
    assert best is not None
    return best


def _better(a: StabilityReport, b: StabilityReport) -> bool:
    if a.condition_1 != b.condition_1:
        return a.condition_1
    if a.condition_1:
        return a.quantities["Delta"] > b.quantities["Delta"]
    return a.quantities["lambda_min_Phi"] > b.quantities["lambda_min_Phi"]
