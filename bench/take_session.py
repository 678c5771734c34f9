"""Alias of bench.takes, which now gives the session figures this module used to (open_s, first_edit_s,
drag, unchanged_max_m, seam_jerk_ratio, edit_in_source_rig_cm, export_s, peak_rss_mb) with the rest:

    python -m bench.take_session --data DIR --json OUT   # the same as python -m bench.takes ...
"""

from bench.takes import main

if __name__ == "__main__":
    main()
