"""Index layout of the packed parameter vectors the compiled kernel reads.

Private: the public API builds these vectors from frozen dataclasses
(:meth:`maglev_control.plant.PlantModel.pack`), so no user ever types an index.
"""

# ---- plant parameter vector -------------------------------------------------
KF = 0  # force constant mu0*A*N^2/4                [N m^2 / A^2]
M_ACT = 1  # actual levitated mass m + dm            [kg]
G = 2  # gravitational acceleration                   [m/s^2]
RES = 3  # coil resistance                            [ohm]
LC = 4  # inductance constant mu0*N^2*A/2, L(x)=LC/x  [H m]
TLAG = 5  # current-loop time constant (lag model)    [s]
KC = 6  # chopper current-loop gain (voltage model)   [V/A]
UMAX = 7  # chopper voltage limit                     [V]
IMAX = 8  # coil current limit                        [A]
RAIL = 9  # gap at which the magnet touches the rail  [m]
SKID = 10  # gap at which it rests on its skids       [m]
D_AMP = 11  # disturbance: amplitude of A e^{-a t} sin(w t + phi)   [N]
D_DECAY = 12  # disturbance decay rate a              [1/s]
D_OMEGA = 13  # disturbance angular frequency w       [rad/s]
D_PHASE = 14  # disturbance phase phi                 [rad]
D_STEP = 15  # step force                             [N]
D_STEP_T = 16  # time of the step force               [s]
M_STEP = 17  # mass step (passengers boarding)        [kg]
M_STEP_T = 18  # time of the mass step                [s]
A2_11 = 19  # delayed-state matrix A2 of Eq. 17       [1/s]
A2_12 = 20
A2_21 = 21
A2_22 = 22
A2_TAU = 23  # its delay tau (0: term off)            [s]
A2_FORM = 24  # 0: A2 (X(t-tau) - X_d), 1: A2 X(t-tau) literally
A2_XREF = 25  # target gap used by the deviation form [m]
XMIN = 26  # floor of the gap inside the force law   [m]
LIFT = 27  # gap below which the magnet counts as lifted off its skids [m]
N_PLANT = 28

# ---- plant input models -------------------------------------------------------
MODEL_CURRENT = 0  # ideal current source: i follows the command at once (Eq. 11)
MODEL_CURRENT_LAG = 1  # first-order current loop di/dt = (i_cmd - i)/T
MODEL_VOLTAGE = 2  # coil dynamics Eq. 8/10 behind a chopper with a P current loop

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
