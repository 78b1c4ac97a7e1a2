"""Metrics of one run (lockstep or live), from the two stations' telemetry tables.

Definitions (README, "Metrics"):
- tracking errors: |x - x_imp| (Euclidean over the robot's task axes) for t >= 1 s; max and RMS [mm].
  tracking_error_*_max_all_mm: the same maximum over the whole run, the first second included.
- f_env_peak_n: max |f_env| over the whole run; f_env_mean_n: mean f_env along the approach axis
  (world x) over the hold window; contact_loss_fraction: share of the hold window with f_env_x below
  0.05 N; contact_loss_fraction_from_touch: the same share from the first sample with f_env_x at or
  above 0.05 N to the start of the retract (the end of the hold window), so that touch-and-go
  before the hold counts too (null without a hold or a touch).
- high-frequency (hf) part of a signal: over the hold window, the signal minus its linear trend,
  keeping the Fourier components at or above half the heart frequency; hf RMS is its RMS.
  f_env_hf_rms_n, f_sur_hf_rms_n: of f_env_x and f_sur_x as the sensors read them;
  hf_attenuation_db = 20 log10(hf RMS of k_f f_env_x / hf RMS of f_sur_x), from the SENSED forces
  (what the stations see: on the lab plant after the sensors' noise, bias, ADC and filter);
  hf_attenuation_true_db: the same ratio from the plant's TRUE forces, the tissue contact force the
  plant computes (sim.lockstep truth column contact_fx) and the plant's f_sur before any sensor
  model (device.true_force()); null when the runner did not record them (a live run).
  slave_deviation_hf_rms_mm: of (x_s - (registration + k_p x_m))_x.
- eps_*_rms_final: RMS of |eps| over the last 2 s; mu_*_final: mu_hat at the end.
- heart_rate_est_error_bpm, heart_rate_est_converge_s (heart_rate_metrics; null without the
  simulator's rate, e.g. live runs, or without contact).
"""

from __future__ import annotations

import math

import numpy as np

from console.station import LAYOUT as CL
from slave_station.station import LAYOUT as SL

KEYS = (
    "scenario",
    "heart_rate_bpm",
    "duration_s",
    "tracking_error_master_max_mm",
    "tracking_error_master_rms_mm",
    "tracking_error_slave_max_mm",
    "tracking_error_slave_rms_mm",
    "tracking_error_master_max_all_mm",
    "tracking_error_slave_max_all_mm",
    "f_env_peak_n",
    "f_env_mean_n",
    "contact_loss_fraction",
    "contact_loss_fraction_from_touch",
    "f_env_hf_rms_n",
    "f_sur_hf_rms_n",
    "hf_attenuation_db",
    "hf_attenuation_true_db",
    "slave_deviation_hf_rms_mm",
    "eps_master_rms_final",
    "eps_slave_rms_final",
    "mu_master_final",
    "mu_slave_final",
    "realtime_factor",
    "heart_rate_est_error_bpm",
    "heart_rate_est_converge_s",
)
CONTACT_N = 0.05  # [N]
FINAL_S = 2.0  # [s]
HR_SETTLE_S = 10.0  # the estimator's error counts from this long after first contact [s]
HR_TOL_BPM = 3.0  # converged: within this of the simulator's rate ...
HR_STAY_S = 2.0  # ... for this long without a break [s]


def hf_part(x: np.ndarray, dt: float, f_cut: float) -> np.ndarray:
    """Components of x at or above f_cut [Hz] (linear trend removed first)."""
    n = x.size
    if n < 4:
        return np.zeros_like(x)
    t = np.arange(n)
    x = x - np.polyval(np.polyfit(t, x, 1), t)
    X = np.fft.rfft(x)
    f = np.fft.rfftfreq(n, dt)
    X[f < f_cut] = 0.0
    return np.fft.irfft(X, n)


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else float("nan")


def attenuation_db(k_f: float, f_env_x: np.ndarray, f_sur_x: np.ndarray, dt: float, f_cut: float):
    """20 log10(hf RMS of k_f f_env_x / hf RMS of f_sur_x) [dB]; NaN if f_sur_x has no hf part."""
    hf_env, hf_sur = rms(hf_part(f_env_x, dt, f_cut)), rms(hf_part(f_sur_x, dt, f_cut))
    return 20 * math.log10(k_f * hf_env / hf_sur) if hf_sur > 0 else float("nan")


def contact_loss_from_touch(t: np.ndarray, f_x: np.ndarray, t_end: float | None) -> float:
    """Share of the samples from the first with f_x >= CONTACT_N up to t_end (excluded) that have
    f_x < CONTACT_N; NaN without a touch before t_end or without t_end."""
    if t_end is None:
        return float("nan")
    touched = np.flatnonzero((f_x >= CONTACT_N) & (t < t_end))
    if touched.size == 0:
        return float("nan")
    sel = (t >= t[touched[0]]) & (t < t_end)
    return float(np.mean(f_x[sel] < CONTACT_N))


def _finite(v: float) -> float | None:
    return None if v is None or not math.isfinite(v) else float(round(v, 9))


def compute_metrics(
    scenario: str,
    heart_rate_bpm: float,
    k_f: float,
    console: np.ndarray,
    slave: np.ndarray,
    hold_window: tuple[float, float] | None,
    realtime_factor: float,
    dt: float = 1e-3,
    contact_fx_true: np.ndarray | None = None,
    f_sur_x_true: np.ndarray | None = None,
    truth_rate_bpm: np.ndarray | None = None,
) -> dict[str, object]:
    """The metrics.json dictionary (keys in KEYS; non-finite values become null).

    contact_fx_true (rows of `slave`) and f_sur_x_true (rows of `console`): the plant's true
    tissue force and f_sur along x [N], for hf_attenuation_true_db (null when None).
    truth_rate_bpm: the simulator's instantaneous heart rate per slave row (T,), if known.
    """
    tc, ts = CL.get(console, "t")[:, 0], SL.get(slave, "t")[:, 0]
    duration = float(max(tc[-1], ts[-1]) + dt) if tc.size else 0.0
    em_all = np.linalg.norm(CL.get(console, "x_m") - CL.get(console, "x_imp_m"), axis=1)
    es_all = np.linalg.norm(SL.get(slave, "x_s") - SL.get(slave, "x_imp_s"), axis=1)
    em, es = em_all[tc >= 1.0], es_all[ts >= 1.0]
    f_env = SL.get(slave, "f_env")
    out: dict[str, object] = {
        "scenario": scenario,
        "heart_rate_bpm": float(heart_rate_bpm),
        "duration_s": round(duration, 6),
        "tracking_error_master_max_mm": 1e3 * float(em.max()) if em.size else None,  # NaN in DFR
        "tracking_error_master_rms_mm": 1e3 * rms(em),
        "tracking_error_slave_max_mm": 1e3 * float(es.max()) if es.size else None,
        "tracking_error_slave_rms_mm": 1e3 * rms(es),
        "tracking_error_master_max_all_mm": 1e3 * float(em_all.max()) if em_all.size else None,
        "tracking_error_slave_max_all_mm": 1e3 * float(es_all.max()) if es_all.size else None,
        "f_env_peak_n": float(np.max(np.linalg.norm(f_env, axis=1))) if f_env.size else None,
    }
    f_cut = 0.5 * heart_rate_bpm / 60.0
    nan = float("nan")
    if hold_window is not None:
        hs = (ts >= hold_window[0]) & (ts < hold_window[1])
        hc = (tc >= hold_window[0]) & (tc < hold_window[1])
        fe_x = f_env[hs, 0]
        fs_x = CL.get(console, "f_sur")[hc, 0]
        dev = (SL.get(slave, "x_s") - SL.get(slave, "kp_x_m"))[hs, 0]
        hf_env, hf_sur = rms(hf_part(fe_x, dt, f_cut)), rms(hf_part(fs_x, dt, f_cut))
        true_db = nan
        if contact_fx_true is not None and f_sur_x_true is not None:
            true_db = attenuation_db(k_f, contact_fx_true[hs], f_sur_x_true[hc], dt, f_cut)
        out.update(
            f_env_mean_n=float(fe_x.mean()) if fe_x.size else nan,
            contact_loss_fraction=float(np.mean(fe_x < CONTACT_N)) if fe_x.size else nan,
            contact_loss_fraction_from_touch=contact_loss_from_touch(
                ts, f_env[:, 0], hold_window[1]
            ),
            f_env_hf_rms_n=hf_env,
            f_sur_hf_rms_n=hf_sur,
            hf_attenuation_db=20 * math.log10(k_f * hf_env / hf_sur) if hf_sur > 0 else nan,
            hf_attenuation_true_db=true_db,
            slave_deviation_hf_rms_mm=1e3 * rms(hf_part(dev, dt, f_cut)),
        )
    else:
        for k in (
            "f_env_mean_n",
            "contact_loss_fraction",
            "contact_loss_fraction_from_touch",
            "f_env_hf_rms_n",
            "f_sur_hf_rms_n",
            "hf_attenuation_db",
            "hf_attenuation_true_db",
            "slave_deviation_hf_rms_mm",
        ):
            out[k] = nan
    fin_c, fin_s = tc >= tc[-1] - FINAL_S, ts >= ts[-1] - FINAL_S
    out.update(
        eps_master_rms_final=rms(np.linalg.norm(CL.get(console, "eps_m")[fin_c], axis=1)),
        eps_slave_rms_final=rms(np.linalg.norm(SL.get(slave, "eps_s")[fin_s], axis=1)),
        mu_master_final=float(CL.get(console, "mu_m")[-1, 0]),
        mu_slave_final=float(SL.get(slave, "mu_s")[-1, 0]),
        realtime_factor=realtime_factor,
    )
    out.update(heart_rate_metrics(slave, truth_rate_bpm, dt))
    return {k: (_finite(out[k]) if isinstance(out[k], float) else out[k]) for k in KEYS}


def eps_rms_window(table: np.ndarray, layout, name: str, t0: float, t1: float) -> float:
    """RMS of |eps| over [t0, t1) (for checks that eps has settled at its floor)."""
    t = layout.get(table, "t")[:, 0]
    sel = (t >= t0) & (t < t1)
    return rms(np.linalg.norm(layout.get(table, name)[sel], axis=1))


def heart_rate_metrics(slave: np.ndarray, truth_rate_bpm: np.ndarray | None, dt: float) -> dict:
    """The slave's heart-rate estimate (hr_est, hr_valid) against the simulator's rate.

    First contact: the first row with f_env_x >= CONTACT_N. heart_rate_est_error_bpm: RMS of
    (hr_est - truth) over the rows from HR_SETTLE_S after first contact that have an estimate.
    heart_rate_est_converge_s: time from first contact to the first row from which the estimate
    is valid and within HR_TOL_BPM of the truth for HR_STAY_S without a break (NaN: never).
    """
    nan = float("nan")
    out = {"heart_rate_est_error_bpm": nan, "heart_rate_est_converge_s": nan}
    if truth_rate_bpm is None or not slave.size:
        return out
    t = SL.get(slave, "t")[:, 0]
    contact = np.flatnonzero(SL.get(slave, "f_env")[:, 0] >= CONTACT_N)
    if not contact.size:
        return out
    t_c = float(t[contact[0]])
    est = np.where(SL.get(slave, "hr_valid")[:, 0] > 0.5, SL.get(slave, "hr_est")[:, 0], nan)
    err = est - np.asarray(truth_rate_bpm)[: est.size]
    late = (t >= t_c + HR_SETTLE_S) & np.isfinite(err)
    out["heart_rate_est_error_bpm"] = rms(err[late])
    good = (np.abs(np.nan_to_num(err, nan=np.inf)) <= HR_TOL_BPM) & (t >= t_c)
    need = int(round(HR_STAY_S / dt))
    run = np.convolve(good.astype(int), np.ones(need, int), "valid")  # run[i]: rows i..i+need-1
    ok = np.flatnonzero(run == need)
    if ok.size:
        out["heart_rate_est_converge_s"] = float(t[ok[0]]) - t_c
    return out
