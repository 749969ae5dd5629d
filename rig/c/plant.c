/* See plant.h: the example plant (linear P2, exact ZOH). */
#include "plant.h"

#include <math.h>

static uint64_t splitmix64(uint64_t *s) {
    uint64_t z = (*s += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}

static double uniform01(uint64_t *s) { return ((double)(splitmix64(s) >> 11) + 0.5) / 9007199254740992.0; }

static double gaussian(uint64_t *s) {
    double u1 = uniform01(s), u2 = uniform01(s);
    return sqrt(-2.0 * log(u1)) * cos(6.283185307179586 * u2);
}

int plant_init(plant *p, double k, double t1, double t2, double ts) {
    if (!(isfinite(k) && k > 0 && isfinite(t1) && t1 > 0 && isfinite(t2) && t2 > 0 && isfinite(ts) && ts > 0))
        return -1;
    p->k_n_per_duty = k; p->t1_s = t1; p->t2_s = t2; p->ts_s = ts;
    p->a1 = exp(-ts / t1);
    p->a2 = exp(-ts / t2);
    p->b1 = k * (1.0 - p->a1);
    /* F(Ts) = a2 F0 + c z0 + b2 u, from integrating the second lag over the first lag's response */
    if (fabs(t1 - t2) > 1e-12 * t2) p->c = (p->a1 - p->a2) * t1 / (t1 - t2);
    else p->c = ts / t2 * p->a2;
    p->b2 = k * ((1.0 - p->a2) - p->c);
    p->z = p->f = 0.0;
    p->k = -1;
    return 0;
}

static void measure(plant *p, double duty, rig_sample *out) {
    double y = p->f;
    if (p->noise_n > 0) y += p->noise_n * gaussian(&p->rng);
    if (p->quantum_n > 0) y = p->quantum_n * round(y / p->quantum_n);
    out->k = p->k;
    out->t_s = (double)p->k * p->ts_s;
    out->duty = duty;
    out->force_n = y;
    out->pressure_a_pa = out->pressure_b_pa = out->current_a = out->speed_rad_s = out->supply_power_w = 0.0;
    out->position_m = p->stiffness_n_per_m > 0 ? p->f / p->stiffness_n_per_m : 0.0;
}

double plant_equilibrium_duty(const plant *p, double preload_n) { return preload_n / p->k_n_per_duty; }

int plant_start(plant *p, double preload_n, rig_sample *out) {
    double u0 = plant_equilibrium_duty(p, preload_n);
    if (!isfinite(u0) || fabs(u0) > 1.0) return -1;
    p->rng = p->seed ^ 0x5DEECE66DULL;
    p->z = p->f = preload_n;
    p->k = 0;
    measure(p, u0, out);
    return 0;
}

void plant_step(plant *p, double duty, rig_sample *out) {
    double z = p->z, f = p->f;
    p->z = p->a1 * z + p->b1 * duty;
    p->f = p->a2 * f + p->c * z + p->b2 * duty;
    p->k++;
    measure(p, duty, out);
}

void plant_stop(plant *p) { (void)p; /* a real rig: PWM output to 0 */ }
