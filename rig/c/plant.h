/* The plant hook: where a target's real I/O goes.
 *
 * A real rig side replaces plant_start / plant_step / plant_stop with its I/O: write the duty to
 * the PWM stage, wait for the end of the period (the server's clock does that in real-time pace),
 * read the load cell and the other channels. The example is a linear P2 model
 *     F(s) / u(s) = K / ((1 + T1 s)(1 + T2 s))   (N per unit duty)
 * discretised exactly with a zero-order hold on u at Ts, with an optional noisy, quantised load
 * cell (Gaussian noise of noise_n rms, rounded to quantum_n).
 */
#ifndef WB_PLANT_H
#define WB_PLANT_H

#include <stdint.h>

/* One sample, SI units: the channels of the protocol's sample frame. */
typedef struct {
    long long k;
    double t_s, duty, force_n, pressure_a_pa, pressure_b_pa, current_a, speed_rad_s, position_m, supply_power_w;
} rig_sample;

typedef struct {
    /* parameters */
    double k_n_per_duty, t1_s, t2_s, ts_s;
    double noise_n, quantum_n;
    double stiffness_n_per_m;  /* > 0: position = force / stiffness (the spring), else 0 */
    uint64_t seed;
    /* ZOH coefficients: z' = a1 z + b1 u ; F' = a2 F + c z + b2 u */
    double a1, b1, a2, c, b2;
    /* state */
    double z, f;
    long long k;
    uint64_t rng;
} plant;

/* Compute the ZOH coefficients; -1 if a parameter is not finite and > 0. */
int plant_init(plant *p, double k_n_per_duty, double t1_s, double t2_s, double ts_s);
/* Rest at preload_n (duty u0 = preload / K held before k = 0); sample k = 0. -1 if |u0| > 1. */
int plant_start(plant *p, double preload_n, rig_sample *out);
/* Hold duty (already in [-1, 1]) over one period; the sample at its end. */
void plant_step(plant *p, double duty, rig_sample *out);
/* Release the actuator (duty 0). */
void plant_stop(plant *p);
/* The equilibrium duty of the last start. */
double plant_equilibrium_duty(const plant *p, double preload_n);

#endif
