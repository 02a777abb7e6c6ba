"""The lab: live sessions (simulated or on the robots), headless jobs, the run store, sweeps and pacing.

The REST API (:mod:`app.api`) and the browser console (:mod:`app.console`) both drive the lab and
never each other.
"""
