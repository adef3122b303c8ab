"""Window corrections and amplitude formats against analytic sinusoids and Parseval."""

from __future__ import annotations

import numpy as np
import pytest
from torsion.ingest.tracking.spectrum import (
    amplitude_spectrum,
    averaged_spectrum,
    correction_factors,
    window_array,
)

RATE = 1024.0


def test_hanning_correction_factors_are_the_textbook_values():
    # Testlab / Brüel & Kjær: Hanning amplitude correction 2.00, energy correction 1.63.
    f = correction_factors(window_array("hann", 4096))
    assert f["amplitude"] == pytest.approx(2.0, rel=1e-9)
    assert f["energy"] == pytest.approx(np.sqrt(8.0 / 3.0), rel=1e-9)  # 1.633
    u = correction_factors(window_array("uniform", 100))
    assert u["amplitude"] == pytest.approx(1.0) and u["energy"] == pytest.approx(1.0)


@pytest.mark.parametrize("amplitude, factor", [("peak", 1.0), ("rms", 2**-0.5), ("pp", 2.0)])
def test_bin_centred_sine_reads_its_amplitude_with_amplitude_correction(amplitude, factor):
    a = 7.5
    t = np.arange(1024) / RATE
    f, v = amplitude_spectrum(a * np.sin(2 * np.pi * 50.0 * t + 0.4), RATE, amplitude=amplitude)
    k = int(np.argmax(v))
    assert f[k] == pytest.approx(50.0)
    assert v[k] == pytest.approx(a * factor, rel=1e-9)
    _, v_db = amplitude_spectrum(
        a * np.sin(2 * np.pi * 50.0 * t), RATE, amplitude=amplitude, db=True
    )
    assert v_db[k] == pytest.approx(20 * np.log10(a * factor), abs=1e-9)


def test_energy_correction_band_sum_gives_rms_of_an_off_bin_sine():
    a = 3.0
    t = np.arange(1024) / RATE
    x = a * np.cos(2 * np.pi * 50.37 * t)  # between lines
    f, lines = amplitude_spectrum(x, RATE, correction="energy", amplitude="rms")
    band = np.abs(f - 50.37) <= 4.0
    assert np.sqrt(np.sum(lines[band] ** 2)) == pytest.approx(a / np.sqrt(2), rel=2e-3)
    # The single peak line under-reads (scalloping and the 2.00/1.63 ratio): a band is needed.
    assert lines.max() < 0.85 * a / np.sqrt(2)


def test_flattop_reads_an_off_bin_sine_within_two_tenths_of_a_percent():
    t = np.arange(1024) / RATE
    _, v = amplitude_spectrum(2.0 * np.cos(2 * np.pi * 50.5 * t), RATE, window="flattop")
    assert v.max() == pytest.approx(2.0, rel=2e-3)  # flattopwin scalloping: 0.01 dB = 0.1 %
    _, h = amplitude_spectrum(2.0 * np.cos(2 * np.pi * 50.5 * t), RATE, window="hann")
    assert h.max() == pytest.approx(2.0 * 0.8488, rel=2e-3)  # Hanning scalloping loss, 1.42 dB


def test_parseval_broadband_noise_energy_correction_vs_amplitude_correction():
    rng = np.random.default_rng(3)
    sigma = 2.0
    x = rng.normal(0.0, sigma, 2**18)
    _, energy = averaged_spectrum(x, RATE, frame_s=1.0, correction="energy", amplitude="rms")
    assert np.sqrt(np.sum(energy**2)) == pytest.approx(sigma, rel=0.01)
    _, amp = averaged_spectrum(x, RATE, frame_s=1.0, correction="amplitude", amplitude="rms")
    # Amplitude correction over-reads noise power by (2.00 / 1.63)² = 1.5 for Hanning.
    assert np.sum(amp**2) / np.sum(energy**2) == pytest.approx(1.5, rel=1e-6)
