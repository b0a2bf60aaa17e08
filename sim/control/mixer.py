"""Control signal mixing (model.md eq. 34): four channel increments to four PWM duties."""
from numba import njit


@njit(cache=True)
def mix(u_th, u_phi, u_theta, u_psi, pwm_min, pwm_max, enabled, u):
    """Write the rotor duties (1 rear, 2 front, 3 left, 4 right) into u.

    Channel increments are PWM duty above idle; a positive channel command gives a
    positive moment on its axis (roll right-side down, pitch nose down, yaw nose left).
    With the motors disabled every rotor gets the idle duty.
    """
    if not enabled:
        for i in range(4):
            u[i] = pwm_min
        return
    u[0] = pwm_min + u_th + u_theta - u_psi
    u[1] = pwm_min + u_th - u_theta - u_psi
    u[2] = pwm_min + u_th + u_phi + u_psi
    u[3] = pwm_min + u_th - u_phi + u_psi
    for i in range(4):
        if u[i] < pwm_min:
            u[i] = pwm_min
        elif u[i] > pwm_max:
            u[i] = pwm_max
