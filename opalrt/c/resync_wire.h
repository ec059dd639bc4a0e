/*
 * resync_wire.h -- the resync `opal-asyncip` frame and signal slots, for users who build their
 * own OPAL-RT asynchronous process or S-function.
 *
 * C99, header only, no allocation, no dependency beyond <stdint.h>, <stddef.h>, <string.h>.
 * Byte order is explicit: every field is assembled byte by byte as little-endian, so the code
 * is correct on any host and does not rely on `#pragma pack`.
 *
 * Frame (what OPAL-RT's AsyncIP example sends, packed, little-endian):
 *
 *   offset  size  field
 *        0     2  dev_id   int16   sender's device id
 *        2     4  msg_id   int32   sequence number
 *        6     2  msg_len  int16   data bytes = 8 * n
 *        8   8*n  data     n x double (IEEE-754 binary64), n <= 64
 *
 * A datagram whose size is not exactly 8 + msg_len is rejected, as both sides do.
 * The Rust side is hil-bridge::wire::opal_asyncip; golden vectors shared by both live in
 * opalrt/golden/ and are checked by `cargo test -p hil-bridge --test c_header`.
 */
#ifndef RESYNC_WIRE_H
#define RESYNC_WIRE_H

#include <stddef.h>
#include <stdint.h>
#include <string.h>

#ifdef __cplusplus
extern "C" {
#endif

#define RESYNC_ASYNCIP_HEADER_LEN 8
#define RESYNC_ASYNCIP_MAX_VALUES 64
#define RESYNC_ASYNCIP_MAX_LEN (RESYNC_ASYNCIP_HEADER_LEN + 8 * RESYNC_ASYNCIP_MAX_VALUES)

/* Return codes: >= 0 success (a count), < 0 one of these. Same meanings as the Rust
 * WireError variants of the same names. */
enum resync_status {
    RESYNC_OK = 0,
    RESYNC_ERR_TRUNCATED = -1,        /* fewer than 8 bytes */
    RESYNC_ERR_LENGTH_MISMATCH = -2,  /* size != 8 + msg_len */
    RESYNC_ERR_BAD_MSG_LEN = -3,      /* msg_len negative or not a multiple of 8 */
    RESYNC_ERR_TOO_MANY_VALUES = -4,  /* more than 64 values, or more than the caller's capacity */
    RESYNC_ERR_BUFFER_TOO_SMALL = -5, /* encode: output buffer too small */
    RESYNC_ERR_NULL = -6              /* a required pointer is NULL */
};

static inline const char *resync_strerror(int status)
{
    switch (status) {
    case RESYNC_ERR_TRUNCATED: return "truncated";
    case RESYNC_ERR_LENGTH_MISMATCH: return "length-mismatch";
    case RESYNC_ERR_BAD_MSG_LEN: return "bad-msg-len";
    case RESYNC_ERR_TOO_MANY_VALUES: return "too-many-values";
    case RESYNC_ERR_BUFFER_TOO_SMALL: return "buffer-too-small";
    case RESYNC_ERR_NULL: return "null-pointer";
    default: return status >= 0 ? "ok" : "unknown";
    }
}

/* The header as decoded. (The AsyncIP example declares the same fields as a packed struct;
 * this one is not packed and is never copied onto the wire directly.) */
typedef struct {
    int16_t dev_id;
    int32_t msg_id;
    int16_t msg_len;
} resync_asyncip_header;

/* --- little-endian primitives ------------------------------------------------------------ */

static inline void resync_put_u16le(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)(v & 0xffu);
    p[1] = (uint8_t)(v >> 8);
}

static inline void resync_put_u32le(uint8_t *p, uint32_t v)
{
    int i;
    for (i = 0; i < 4; i++) p[i] = (uint8_t)(v >> (8 * i));
}

static inline void resync_put_f64le(uint8_t *p, double v)
{
    uint64_t u;
    int i;
    memcpy(&u, &v, sizeof u);
    for (i = 0; i < 8; i++) p[i] = (uint8_t)(u >> (8 * i));
}

static inline uint16_t resync_get_u16le(const uint8_t *p)
{
    return (uint16_t)(p[0] | ((uint16_t)p[1] << 8));
}

static inline uint32_t resync_get_u32le(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static inline double resync_get_f64le(const uint8_t *p)
{
    uint64_t u = 0;
    double v;
    int i;
    for (i = 0; i < 8; i++) u |= (uint64_t)p[i] << (8 * i);
    memcpy(&v, &u, sizeof v);
    return v;
}

/* Two's-complement reinterpretation without implementation-defined conversions. */
static inline int16_t resync_i16(uint16_t u)
{
    return u <= 0x7fffu ? (int16_t)u : (int16_t)(-(int32_t)(0xffffu - u) - 1);
}

static inline int32_t resync_i32(uint32_t u)
{
    return u <= 0x7fffffffu ? (int32_t)u : (int32_t)(-(int64_t)(0xffffffffu - u) - 1);
}

/* --- frames ------------------------------------------------------------------------------ */

/* Encode n values (0..64) into buf (capacity cap bytes). Returns the frame length 8 + 8n, or
 * a negative resync_status. Bytes after the frame are not touched. O(n). */
static inline int resync_asyncip_encode(uint8_t *buf, size_t cap, int16_t dev_id, int32_t msg_id,
                                        const double *values, int n)
{
    size_t len;
    int i;
    if (buf == NULL || (values == NULL && n > 0)) return RESYNC_ERR_NULL;
    if (n < 0 || n > RESYNC_ASYNCIP_MAX_VALUES) return RESYNC_ERR_TOO_MANY_VALUES;
    len = RESYNC_ASYNCIP_HEADER_LEN + 8u * (size_t)n;
    if (cap < len) return RESYNC_ERR_BUFFER_TOO_SMALL;
    resync_put_u16le(buf + 0, (uint16_t)dev_id);
    resync_put_u32le(buf + 2, (uint32_t)msg_id);
    resync_put_u16le(buf + 6, (uint16_t)(8 * n));
    for (i = 0; i < n; i++) resync_put_f64le(buf + RESYNC_ASYNCIP_HEADER_LEN + 8 * i, values[i]);
    return (int)len;
}

/* Check and decode one datagram of len bytes. On success fills *hdr (may be NULL), writes the
 * values into values[0..n) and returns n; values may be NULL only if cap is 0. A frame with
 * more than cap values is RESYNC_ERR_TOO_MANY_VALUES. O(n). */
static inline int resync_asyncip_decode(const uint8_t *buf, size_t len, resync_asyncip_header *hdr,
                                        double *values, int cap)
{
    int16_t msg_len;
    int n, i;
    if (buf == NULL && len > 0) return RESYNC_ERR_NULL;
    if (len < RESYNC_ASYNCIP_HEADER_LEN) return RESYNC_ERR_TRUNCATED;
    msg_len = resync_i16(resync_get_u16le(buf + 6));
    if (msg_len < 0 || msg_len % 8 != 0) return RESYNC_ERR_BAD_MSG_LEN;
    n = msg_len / 8;
    if (n > RESYNC_ASYNCIP_MAX_VALUES) return RESYNC_ERR_TOO_MANY_VALUES;
    if (len != (size_t)RESYNC_ASYNCIP_HEADER_LEN + (size_t)msg_len) return RESYNC_ERR_LENGTH_MISMATCH;
    if (n > cap) return RESYNC_ERR_TOO_MANY_VALUES;
    if (values == NULL && n > 0) return RESYNC_ERR_NULL;
    if (hdr != NULL) {
        hdr->dev_id = resync_i16(resync_get_u16le(buf + 0));
        hdr->msg_id = resync_i32(resync_get_u32le(buf + 2));
        hdr->msg_len = msg_len;
    }
    for (i = 0; i < n; i++) values[i] = resync_get_f64le(buf + RESYNC_ASYNCIP_HEADER_LEN + 8 * i);
    return n;
}

/* --- signal slots (the default maps; `resync opal-map` prints the configured ones) -------- */

/* plant -> controller: seq, t_sim, echo_seq, then per DG k = 1..N:
 * omega, v_od, p, q, omega_n, v_n. */
#define RESYNC_P2C_SEQ 0
#define RESYNC_P2C_T_SIM 1
#define RESYNC_P2C_ECHO_SEQ 2
#define RESYNC_P2C_PER_DG 6
enum resync_p2c_dg_signal {
    RESYNC_P2C_OMEGA = 0,   /* rad/s */
    RESYNC_P2C_V_OD = 1,    /* V */
    RESYNC_P2C_P = 2,       /* W */
    RESYNC_P2C_Q = 3,       /* var */
    RESYNC_P2C_OMEGA_N = 4, /* rad/s, setpoint integrated by the model */
    RESYNC_P2C_V_N = 5      /* V, setpoint integrated by the model */
};
/* Slot of signal `sig` of DG `k` (1-based). */
#define RESYNC_P2C_DG(k, sig) (3 + RESYNC_P2C_PER_DG * ((k)-1) + (sig))
#define RESYNC_P2C_LEN(n_dg) (3 + RESYNC_P2C_PER_DG * (n_dg))

/* controller -> plant: seq, echo_seq, then per DG k: u_f, u_v, then mode. */
#define RESYNC_C2P_SEQ 0
#define RESYNC_C2P_ECHO_SEQ 1
#define RESYNC_C2P_PER_DG 2
enum resync_c2p_dg_signal {
    RESYNC_C2P_U_F = 0, /* rad/s^2: d(omega_n)/dt */
    RESYNC_C2P_U_V = 1  /* V/s: d(V_n)/dt */
};
#define RESYNC_C2P_DG(k, sig) (2 + RESYNC_C2P_PER_DG * ((k)-1) + (sig))
#define RESYNC_C2P_MODE(n_dg) (2 + RESYNC_C2P_PER_DG * (n_dg))
#define RESYNC_C2P_LEN(n_dg) (3 + RESYNC_C2P_PER_DG * (n_dg))

/* --- model-side watchdog ------------------------------------------------------------------ */

/* The model integrates the rates it receives. If the controller's `seq` stops advancing for
 * longer than `timeout_s`, the model must stop integrating: apply zero rates (setpoints hold).
 * Call once per model step with the last received seq and the step size.
 * Returns 1 while the watchdog is tripped (use zero rates), 0 otherwise. */
typedef struct {
    uint32_t last_seq;
    int have_seq;
    double silent_s;
    int open; /* resync_watchdog_gate: the secondary input is switched out */
} resync_watchdog;

/* The controller frame's `mode` slot (RESYNC_C2P_MODE): sync, run, fail-safe. */
#define RESYNC_MODE_SYNC 0
#define RESYNC_MODE_RUN 1
#define RESYNC_MODE_FAILSAFE 2

static inline void resync_watchdog_init(resync_watchdog *w)
{
    w->last_seq = 0;
    w->have_seq = 0;
    w->silent_s = 0.0;
    w->open = 0;
}

static inline int resync_watchdog_step(resync_watchdog *w, uint32_t seq, double dt_s, double timeout_s)
{
    if (!w->have_seq || seq != w->last_seq) {
        /* Any change counts as progress, so a restarted controller (seq back to 0) is
         * accepted at once. Before the first frame the received rates are zero anyway. */
        w->have_seq = 1;
        w->last_seq = seq;
        w->silent_s = 0.0;
        return 0;
    }
    w->silent_s += dt_s;
    return w->silent_s > timeout_s;
}

/* resync_watchdog_step with the frame's mode, as the bundled emulator does it: returns 1 while
 * the secondary input must stay switched out (zero rates and no injected attack: setpoints
 * hold). It opens when `seq` has not advanced for `timeout_s`, and closes again only on a run
 * frame (mode 1): a controller that is back but still sends fail-safe or sync frames commands
 * no rates, so its DG stays on primary droop until it runs. Call once per model step with the
 * last received seq and mode. */
static inline int resync_watchdog_gate(resync_watchdog *w, uint32_t seq, double mode, double dt_s,
                                       double timeout_s)
{
    if (resync_watchdog_step(w, seq, dt_s, timeout_s))
        w->open = 1;
    else if (w->open && mode == RESYNC_MODE_RUN)
        w->open = 0;
    return w->open;
}

#ifdef __cplusplus
}
#endif

#endif /* RESYNC_WIRE_H */
