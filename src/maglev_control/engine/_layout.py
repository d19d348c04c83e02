"""The engine's own conventions: run status codes and the lane matrix's live row.

A plant plug's packed parameters and lane rows are its own (the magnet's:
:mod:`maglev_control.plants._magnet`); these few numbers are what every plug and
the kernel share.
"""

#: row of a plug's lane matrix Q that is 1 while the run goes on and 0 once it ended
Q_LIVE = 0

# ---- run status codes -----------------------------------------------------------
ST_COMPLETED = 0
ST_RAIL = 1
ST_SKID = 2
ST_DIVERGED = 3
ST_BAD_COMMAND = 4  # the controller's command was not finite: reported as "diverged"

STATUS_NAMES = ("completed", "rail_contact", "skid_contact", "diverged", "diverged")
#: what ended a run, where the status name alone does not say it
STATUS_REASONS = ("", "", "", "",
                  "the controller's command was not a finite number (a compiled law missing "
                  "from the dispatch, or a law that divided by zero)")
