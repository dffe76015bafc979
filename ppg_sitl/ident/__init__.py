"""The model against measured data (issue 7): ``ppg-sitl synth`` and ``ppg-sitl diagnose``.

logs.py      CSV logs (documented header; ``ppg-sitl simulate`` CSVs too), validation, segments
tlog.py      MAVLink tlogs as ``ppg-sitl run`` writes them
kernel.py    the compiled batch replay (the only compiled module here: keep edits rare)
replay.py    initial condition, shooting windows re-anchored on heading and position, residuals
effects.py   the library: each effect implements the ``Effect`` protocol
fit.py       batched Levenberg-Marquardt with multi-start, covariance, flat directions
stats.py     RMS, bias, Theil U and its split, Ljung-Box, spectra and peaks, input cross-correlation
diagnose.py  grid + fit on training data, held-out evidence, decision (cause / none / ambiguous)
synth.py     measured-looking logs with one hidden effect
overlay.py   the fitted extension as a vehicle overlay (``base:`` + changed keys / ``extensions:``)
report.py    Markdown + PNG report and the text summary

Seams left for later work: ``relative_roll`` (k_roll, c_roll) registers in effects.LIBRARY once the
9-DOF model exists (its Variant needs a model selector that the replay kernel honours); the robust
``ppg-sitl calibrate`` can reuse ``fit.fit_batch`` (multi-start tracks, flat directions).
"""
