/* turret-arc driver contract, payload layout version 1 (docs/driver-contract.md).
 *
 * The two payloads of the iceoryx2 publish-subscribe services `<prefix>/state` (a driver publishes
 * TurretStateSample) and `<prefix>/command` (a driver subscribes to TurretCommandSample), for drivers written
 * on iceoryx2's C or C++ bindings. Register them under the type names below (the layout version is part of
 * the name, so a peer built with another layout is refused by iceoryx2 itself), with size and alignment of the
 * structs, no user header, and the QoS and attributes of docs/driver-contract.md.
 *
 * Checked against the Rust definition (ipc-types) by tests/drivers/layout.rs: every offsetof and sizeof.
 * All integers little-endian as the machine's; angles rad, rates rad/s, accelerations rad/s^2, voltages V,
 * times *_ns in ns of CLOCK_MONOTONIC, t_s in s. No pointers: the samples live in shared memory.
 */
#ifndef TURRET_CONTRACT_H
#define TURRET_CONTRACT_H

#include <stdint.h>

#define TURRET_CONTRACT_VERSION 2
/* Service attribute turret.timing (contract version 2): the timing the driver implements. */
#define TURRET_TIMING_NEXT_PERIOD "next-period"
#define TURRET_TIMING_SAME_PERIOD "same-period"
#define TURRET_LAYOUT_VERSION 1
#define TURRET_STATE_TYPE_NAME "turret::StateSample.v1"
#define TURRET_COMMAND_TYPE_NAME "turret::CommandSample.v1"

/* TurretStateSample.flags */
#define TURRET_STATE_FROZEN (1u << 0)            /* model clock frozen at t = 0: no command yet */
#define TURRET_STATE_ROUND_TRIP_VALID (1u << 1)  /* round_trip_ns holds the previous command's round trip */
#define TURRET_STATE_SAFE_APPLIED (1u << 2)      /* the driver's watchdog fired: it applies its safe command */
#define TURRET_STATE_LOCKSTEP (1u << 3)          /* lock-step: no clocks, stamps are model time */
#define TURRET_STATE_DIVERGED (1u << 4)          /* the last finite state of a diverged plant: it stops */

/* TurretCommandSample.flags */
#define TURRET_COMMAND_END_OF_RUN (1u << 0)   /* the run is over: apply the safe state and stop */
#define TURRET_COMMAND_SAFE_COMMAND (1u << 1) /* the controller's safe command (0 V), not the law's output */

typedef struct TurretStateSample {
    uint64_t seq;                      /* tick index k (lock-step: the step); +1 per published state */
    uint64_t step;                     /* model periods integrated since t = 0 */
    uint64_t t_sample_ns;              /* when sampled, CLOCK_MONOTONIC ns (lock-step: model time, ns) */
    double t_s;                        /* model time of the sample, s */
    double theta_rad[2];               /* joint angles [turret, barrel] */
    double theta_dot_rad_s[2];         /* joint rates */
    double theta_bar_rad[2];           /* road excitation (base motion) as an IMU gives it */
    double theta_bar_dot_rad_s[2];     /* its rate */
    double theta_bar_ddot_rad_s2[2];   /* its acceleration */
    double applied_u_v[2];             /* [u_m, u_c] applied over the period that ended with this sample */
    uint64_t plant_wake_ns;            /* the driver's wake-up latency of this tick (0 if unknown) */
    uint64_t round_trip_ns;            /* previous command: t_publish_ns - t_state_ns (ROUND_TRIP_VALID) */
    uint32_t flags;                    /* TURRET_STATE_* */
    uint32_t reserved;                 /* 0 */
} TurretStateSample;

typedef struct TurretCommandSample {
    uint64_t answers_seq;   /* seq of the state this command answers */
    uint64_t t_state_ns;    /* t_sample_ns of that state (0 for a safe command without a state) */
    uint64_t t_publish_ns;  /* when published, CLOCK_MONOTONIC ns */
    uint64_t cycle;         /* controller cycle index */
    double u_v[2];          /* [u_m, u_c] to apply, V */
    double alpha_hat;       /* the law's adaptive gain, for monitoring */
    uint32_t flags;         /* TURRET_COMMAND_* */
    uint32_t law_flags;     /* the law's per-cycle flags, for monitoring */
} TurretCommandSample;

#endif /* TURRET_CONTRACT_H */
