"""Regenerate the analysis plots in docs/img/ (bundled drive and simulation only: no NC data).

    .venv/bin/python docs/img/make_analysis_plots.py
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from navd.analysis.events import detect
from navd.analysis.inputs import ImuLog, load_imu
from navd.analysis.noise_report import analyse
from navd.analysis.plots import allan_plot, events_plot, frame_stats_plot, spectrum_plot
from navd.analysis.simulate import imu_noise
from navd.analysis.stats import stats_report
from navd.data import bundled_drive_path
from navd.estimation.alignment import mounting_matrix
from navd.recording import open_recording

IMG = Path(__file__).resolve().parent
DEG = math.pi / 180


def simulated_log(warmup: bool = True) -> ImuLog:
    """3 h at 20 Hz of a MotionNode-like unit: gyro N 2 deg/sqrt(h), B 50 deg/h, K 300 deg/h/sqrt(h);
    accel N 0.06 m/s/sqrt(h), B 2.9e-4 m/s^2, K 0.002 m/s^2/sqrt(h) (thesis Table 3.1/3.2 order),
    quantised, optionally with a warm-up drift of the accelerometer bias (0.03 m/s^2, tau 400 s)."""
    rate, n = 20.0, int(3 * 3600 * 20)
    g = imu_noise(n, rate, n_wn=2 * DEG / 60, b=50 * DEG / 3600, k=300 * DEG / 216000, channels=3, seed=1)
    a = imu_noise(n, rate, n_wn=0.06 / 60, b=2.9e-4, k=0.002 / 60, channels=3, seed=2)
    t = np.arange(n) / rate
    a += np.array([-0.1418, 0.2275, -9.9])
    if warmup:
        a += 0.03 * np.exp(-t / 400.0)[:, None]
    a = np.round(a / 0.0048) * 0.0048
    ch = {f"gyro_{ax}": g[:, i] for i, ax in enumerate("xyz")} | {f"accel_{ax}": a[:, i] for i, ax in enumerate("xyz")}
    return ImuLog(t_s=t, channels=ch, rate_hz=rate, source="simulated MEMS IMU (3 h, 20 Hz)")


def main() -> None:
    allan_plot(analyse(simulated_log(warmup=False)), IMG / "allan_simulated.png",
               title="simulated MEMS IMU, 3 h at 20 Hz (gyro N 2, B 50, K 300; accel N 0.06, B 2.9e-4): points, 1-sigma bands, fit")
    sim = simulated_log()
    frame_stats_plot(stats_report(sim, frame=1000), IMG / "frames_simulated.png",
                     title="simulated MEMS IMU: 1000-sample frames (accelerometer warm-up, tau 400 s)")

    drive = load_imu(bundled_drive_path())
    still = drive.window(0.0, 33.0)  # the drive's first standstill, engine idling
    allan_plot(analyse(still), IMG / "allan_drive_standstill.png",
               title="bundled drive_0708, first 33 s at standstill (engine idling)")
    rep = stats_report(still, frame=100)
    spectrum_plot(rep, IMG / "spectrum_drive_standstill.png",
                  title="bundled drive_0708 standstill: the engine's idle line at ~31 Hz")
    spectrum_plot(stats_report(drive, frame=1000), IMG / "spectrum_drive.png", title="bundled drive_0708, whole drive")

    rec = open_recording(bundled_drive_path())
    msgs = [m.value for m in rec.messages(topics=["/imu", "/gnss/fix"])]
    events, _ = detect(msgs, rec.config())
    imu = [m for m in msgs if hasattr(m, "accel_mps2")]
    gn = [m for m in msgs if not hasattr(m, "accel_mps2") and m.speed_mps is not None]
    t0 = imu[0].t
    from scipy import signal

    c = mounting_matrix(rec.config().imu.mounting_rpy_deg)
    av = np.array([m.accel_mps2 for m in imu]) @ c.T
    fwd = signal.sosfiltfilt(signal.butter(2, 2.0, fs=100.0, output="sos"), av[:, 0])
    tt = np.array([m.t for m in imu]) - t0
    sos = signal.butter(4, [8, 45], btype="band", fs=100.0, output="sos")
    vb = signal.sosfiltfilt(sos, av, axis=0)
    k = vb.shape[0] // 100
    vib = np.sqrt((vb[: k * 100] ** 2).sum(axis=1).reshape(k, 100).mean(axis=1))
    from dataclasses import replace

    shifted = [replace(e, t=e.t - t0) for e in events]
    events_plot(tt, fwd, np.array([m.t for m in gn]) - t0, np.array([m.speed_mps for m in gn]), shifted,
                IMG / "events_drive.png", title="navd events on the bundled drive_0708",
                vib_t_s=np.arange(k) + 0.5, vib_rms=vib)
    print("written:", ", ".join(p.name for p in sorted(IMG.glob("*.png"))))


if __name__ == "__main__":
    main()
