"""The self-calibration the tests run when they need its whole chain but not its length:
the same turn list in 216 s of path instead of 615 s (two fine turns, the coarse
alignment ending in a dwell)."""

SHORT_SELFCAL = {"calibration_s": 150.0, "fine_alignment_s": 66.25, "fine_turns": 2,
                 "coarse_s": 129.3}
# as ``--set`` values
SHORT_SELFCAL_SETS = [f"procedure.self-calibration.{k}={v:g}" for k, v in SHORT_SELFCAL.items()]
