"""Channel of the paper (eq. 26-37) in the simulator's units (electrons), and the data rate.

The paper gives the structure of its noise model but none of its constants; the simulator
(:mod:`occjax.sim`) fixes them as a pixel model: an LED that is on delivers ``R`` electrons per
second to each pixel it covers (``Scenario.radiance_e_per_s``; surface brightness does not fall
with distance, the LED image shrinks instead), plus ambient ``A`` e-/s, dark current, Poisson shot
noise, Gaussian read noise and 8-bit quantisation (:class:`occjax.sim.SensorModel`). Mapping:

- eq. (26) ``P_r = int_0^T h p(t) dt`` -> electrons of one row exposed for ``T`` over a square
  wave of frequency ``f_s`` (50 % duty): ``t_on`` ranges over ``[t_min, t_max]`` with the row's
  phase, ``t_max - t_min = min(tau, h) - max(0, tau - h)``, ``h = 1 / (2 f_s)``,
  ``tau = T mod 2h`` (:func:`on_time_range`).
- eq. (27)-(30) path loss and lens blur -> the number of pixels of one stripe inside the LED
  image, ``n_pix = w_s * l f / D`` (``w_s = 1 / (2 f_s t_r)``, eq. 20; chord ``l f / D`` of an
  LED of diameter ``l`` at distance ``D``; a Gaussian PSF of ``psf_sigma_px`` widens nothing in
  the sum but mixes neighbouring stripes, counted as ISI below).
- eq. (31)-(33) shot + thermal noise -> per pixel variance ``E_mean + dark T + read^2 +
  1 / (12 g^2)`` (``g`` DN per electron), summed over ``n_pix``.
- eq. (34) inter-symbol interference ``mu^2 P_rISI^2`` -> the pedestal ``R t_min`` of light from
  the neighbouring pulses inside one exposure, squared and summed coherently like the signal.
- eq. (35)-(36) ``SNR = S / N`` with ``S = (n_pix R (t_max - t_min))^2``; ``SINR = S / (N + I)``.
- eq. (37) ``BER = Q(sqrt(SNR))``.

Data rate (Fig. 20): one sampling symbol per frame; the paper framing carries
``id_bits`` data bits in ``2 + 2 id_bits`` symbols (:func:`data_rate_bps`).
"""

from __future__ import annotations

import numpy as np
from scipy import stats


def on_time_range(exposure_s, f_hz):
    """(t_min, t_max) s of on-time collected by one row exposed ``exposure_s`` over a 50 % square
    wave at ``f_hz`` (over all phases)."""
    T = np.asarray(exposure_s, dtype=float)
    h = 0.5 / np.asarray(f_hz, dtype=float)
    k = np.floor(T / (2 * h))
    tau = T - k * 2 * h
    t_min = k * h + np.maximum(0.0, tau - h)
    t_max = k * h + np.minimum(tau, h)
    return t_min, t_max


def channel_snr(
    distance_m,
    exposure_s,
    f_hz=2000.0,
    *,
    radiance_e_per_s,
    ambient_e_per_s=0.0,
    focal_px=650.0,
    led_diameter_m=0.17,
    row_time_s=1 / 24000,
    read_noise_e=3.0,
    dark_e_per_s=50.0,
    gain_dn_per_e=0.05,
    full_well_e=6000.0,
):
    """SNR and SINR (linear) of one stripe decision (eq. 26-36 as mapped in the module doc).

    Arrays broadcast. Returns dict with ``snr``, ``sinr``, ``ber`` (eq. 37, from SNR),
    ``ber_sinr``, ``n_pix``, ``signal_e``, ``isi_e`` (per pixel), ``saturated`` (bool)."""
    D = np.asarray(distance_m, dtype=float)
    T = np.asarray(exposure_s, dtype=float)
    t_min, t_max = on_time_range(T, f_hz)
    stripe_px = 1.0 / (2.0 * f_hz * row_time_s)
    chord_px = led_diameter_m * focal_px / D
    n_pix = stripe_px * chord_px
    e_hi = np.minimum(radiance_e_per_s * t_max + ambient_e_per_s * T, full_well_e)
    e_lo = np.minimum(radiance_e_per_s * t_min + ambient_e_per_s * T, full_well_e)
    sig = e_hi - e_lo
    var_px = 0.5 * (e_hi + e_lo) + dark_e_per_s * T + read_noise_e**2 + 1.0 / (12 * gain_dn_per_e**2)
    S = (n_pix * sig) ** 2
    N = n_pix * var_px
    isi = radiance_e_per_s * t_min
    Iisi = (n_pix * isi) ** 2
    snr = S / N
    sinr = S / (N + Iisi)
    return {
        "snr": snr,
        "sinr": sinr,
        "ber": stats.norm.sf(np.sqrt(snr)),
        "ber_sinr": stats.norm.sf(np.sqrt(sinr)),
        "n_pix": n_pix,
        "signal_e": sig,
        "isi_e": isi,
        "saturated": e_hi >= full_well_e,
    }


def data_rate_bps(fps, id_bits=5, framing="paper"):
    """(raw sampling-symbol rate, Manchester data-bit rate, ID payload rate) in bit/s at ``fps``."""
    fps = np.asarray(fps, dtype=float)
    sync = 2 if framing == "paper" else 4
    data_bits = id_bits if framing == "paper" else id_bits + 1
    packet = sync + 2 * data_bits
    return fps, fps / 2.0, fps * id_bits / packet
