/*
 * test_wire.c -- checks resync_wire.h against the golden vectors the Rust codec emitted, and
 * writes frames for the Rust side to decode.
 *
 *   usage: test_wire GOLDEN_DIR OUT_DIR
 *
 * Run by `cargo test -p hil-bridge --test c_header`, which compiles this file with gcc -std=c99
 * and then decodes OUT_DIR/c_*.bin with the Rust codec. Prints "N passed, M failed".
 */
#include <stdio.h>
#include <string.h>

#include "resync_wire.h"

static int passed, failed;

#define CHECK(cond, ...)                                                                       \
    do {                                                                                       \
        if (cond) {                                                                            \
            passed++;                                                                          \
        } else {                                                                               \
            failed++;                                                                          \
            fprintf(stderr, "FAIL %s:%d: ", __FILE__, __LINE__);                               \
            fprintf(stderr, __VA_ARGS__);                                                      \
            fputc('\n', stderr);                                                               \
        }                                                                                      \
    } while (0)

static long read_file(const char *dir, const char *name, uint8_t *buf, size_t cap)
{
    char path[1024];
    FILE *f;
    long n;
    snprintf(path, sizeof path, "%s/%s", dir, name);
    f = fopen(path, "rb");
    if (f == NULL) {
        fprintf(stderr, "cannot open %s\n", path);
        return -1;
    }
    n = (long)fread(buf, 1, cap, f);
    fclose(f);
    return n;
}

static int write_file(const char *dir, const char *name, const uint8_t *buf, size_t len)
{
    char path[1024];
    FILE *f;
    size_t n;
    snprintf(path, sizeof path, "%s/%s", dir, name);
    f = fopen(path, "wb");
    if (f == NULL) return -1;
    n = fwrite(buf, 1, len, f);
    fclose(f);
    return n == len ? 0 : -1;
}

static int same_bits(double a, double b)
{
    return memcmp(&a, &b, sizeof a) == 0;
}

/* One golden frame: decode the Rust bytes, compare, re-encode, compare bytes. */
static void check_golden(const char *dir, const char *name, int16_t dev_id, int32_t msg_id,
                         const double *expect, int n)
{
    uint8_t file[RESYNC_ASYNCIP_MAX_LEN + 16];
    uint8_t mine[RESYNC_ASYNCIP_MAX_LEN + 16];
    double got[RESYNC_ASYNCIP_MAX_VALUES];
    resync_asyncip_header h;
    long len = read_file(dir, name, file, sizeof file);
    int r, i, ok = 1;
    CHECK(len == 8 + 8 * n, "%s: %ld bytes, expected %d", name, len, 8 + 8 * n);
    if (len < 0) return;
    r = resync_asyncip_decode(file, (size_t)len, &h, got, RESYNC_ASYNCIP_MAX_VALUES);
    CHECK(r == n, "%s: decode returned %d (%s)", name, r, resync_strerror(r));
    if (r != n) return;
    CHECK(h.dev_id == dev_id && h.msg_id == msg_id && h.msg_len == 8 * n,
          "%s: header %d %ld %d", name, h.dev_id, (long)h.msg_id, h.msg_len);
    for (i = 0; i < n; i++) ok &= same_bits(got[i], expect[i]);
    CHECK(ok, "%s: values differ", name);
    memset(mine, 0xA5, sizeof mine);
    r = resync_asyncip_encode(mine, sizeof mine, dev_id, msg_id, expect, n);
    CHECK(r == len, "%s: encode returned %d", name, r);
    CHECK(memcmp(mine, file, (size_t)len) == 0, "%s: C bytes differ from Rust bytes", name);
    CHECK(mine[len] == 0xA5, "%s: encode wrote past the frame", name);
}

static void golden(const char *dir)
{
    const double two_pi_60 = 376.99111843077515;
    double p2c[9], c2p[5], big[64];
    int k;
    p2c[0] = 42; p2c[1] = 0.125; p2c[2] = 41;
    p2c[3] = two_pi_60; p2c[4] = 350.0; p2c[5] = 1000.0; p2c[6] = 250.0;
    p2c[7] = two_pi_60; p2c[8] = 350.0;
    check_golden(dir, "asyncip_p2c_1dg.bin", 1, 42, p2c, 9);

    c2p[0] = 43; c2p[1] = 42; c2p[2] = 0.5; c2p[3] = -0.25; c2p[4] = 0;
    check_golden(dir, "asyncip_c2p_1dg.bin", 2, 43, c2p, 5);

    for (k = 0; k < 64; k++) big[k] = (k - 32) * 0.25;
    big[0] = -0.0;
    big[63] = 1e300;
    check_golden(dir, "asyncip_64.bin", -3, -2, big, 64);

    check_golden(dir, "asyncip_empty.bin", 0, 2147483647, NULL, 0);
}

static void malformed(void)
{
    uint8_t b[RESYNC_ASYNCIP_MAX_LEN + 16];
    double v[RESYNC_ASYNCIP_MAX_VALUES];
    double two[2] = {1.0, -2.5};
    int n = resync_asyncip_encode(b, sizeof b, 1, 42, two, 2);
    CHECK(n == 24, "encode 2 values: %d", n);
    CHECK(resync_asyncip_decode(b, 7, NULL, v, 64) == RESYNC_ERR_TRUNCATED, "truncated");
    CHECK(resync_asyncip_decode(b, 23, NULL, v, 64) == RESYNC_ERR_LENGTH_MISMATCH, "short");
    CHECK(resync_asyncip_decode(b, 25, NULL, v, 64) == RESYNC_ERR_LENGTH_MISMATCH, "long");
    CHECK(resync_asyncip_decode(b, 24, NULL, v, 1) == RESYNC_ERR_TOO_MANY_VALUES, "capacity");
    b[6] = 15;
    CHECK(resync_asyncip_decode(b, 23, NULL, v, 64) == RESYNC_ERR_BAD_MSG_LEN, "odd msg_len");
    b[6] = 0xf8; b[7] = 0xff;
    CHECK(resync_asyncip_decode(b, 24, NULL, v, 64) == RESYNC_ERR_BAD_MSG_LEN, "negative");
    b[6] = (uint8_t)((8 * 65) & 0xff); b[7] = (uint8_t)((8 * 65) >> 8);
    CHECK(resync_asyncip_decode(b, 8 + 8 * 65, NULL, v, 64) == RESYNC_ERR_TOO_MANY_VALUES, "65");
    CHECK(resync_asyncip_encode(b, 23, 1, 42, two, 2) == RESYNC_ERR_BUFFER_TOO_SMALL, "small buf");
    CHECK(resync_asyncip_encode(b, sizeof b, 1, 42, v, 65) == RESYNC_ERR_TOO_MANY_VALUES, "65 enc");
    CHECK(resync_asyncip_encode(NULL, 64, 1, 42, two, 2) == RESYNC_ERR_NULL, "null");
}

static void slots(void)
{
    CHECK(RESYNC_P2C_DG(1, RESYNC_P2C_OMEGA) == 3, "dg1.omega");
    CHECK(RESYNC_P2C_DG(2, RESYNC_P2C_V_OD) == 10, "dg2.v_od");
    CHECK(RESYNC_P2C_LEN(4) == 27, "p2c len");
    CHECK(RESYNC_C2P_DG(2, RESYNC_C2P_U_V) == 5, "dg2.u_v");
    CHECK(RESYNC_C2P_MODE(2) == 6 && RESYNC_C2P_LEN(2) == 7, "mode");
}

static void watchdog(void)
{
    resync_watchdog w;
    int i, tripped = 0;
    resync_watchdog_init(&w);
    CHECK(resync_watchdog_step(&w, 1, 1e-3, 0.01) == 0, "first");
    for (i = 0; i < 10; i++) tripped |= resync_watchdog_step(&w, 1, 1e-3, 0.0105);
    CHECK(!tripped, "10 ms silent is within an 10.5 ms timeout");
    CHECK(resync_watchdog_step(&w, 1, 1e-3, 0.0105) == 1, "11 ms silent trips");
    CHECK(resync_watchdog_step(&w, 2, 1e-3, 0.0105) == 0, "advance clears");
    CHECK(resync_watchdog_step(&w, 0, 1e-3, 0.0105) == 0, "restart to 0 clears");

    /* The gate: opened by silence, kept open by fail-safe frames, closed by a run frame. */
    resync_watchdog_init(&w);
    CHECK(resync_watchdog_gate(&w, 1, RESYNC_MODE_RUN, 1e-3, 0.0105) == 0, "gate: first");
    for (i = 0; i < 11; i++) tripped = resync_watchdog_gate(&w, 1, RESYNC_MODE_RUN, 1e-3, 0.0105);
    CHECK(tripped == 1, "gate: 11 ms silent opens");
    CHECK(resync_watchdog_gate(&w, 2, RESYNC_MODE_FAILSAFE, 1e-3, 0.0105) == 1,
          "gate: a fail-safe frame keeps it open");
    CHECK(resync_watchdog_gate(&w, 3, RESYNC_MODE_SYNC, 1e-3, 0.0105) == 1,
          "gate: a sync frame keeps it open");
    CHECK(resync_watchdog_gate(&w, 4, RESYNC_MODE_RUN, 1e-3, 0.0105) == 0,
          "gate: a run frame closes it");
    CHECK(resync_watchdog_gate(&w, 5, RESYNC_MODE_FAILSAFE, 1e-3, 0.0105) == 0,
          "gate: fail-safe on a closed gate leaves it closed (u = 0, the attack acts)");
}

/* Frames for the Rust side: 2 DGs, every slot a recognisable value. */
static int emit_for_rust(const char *out)
{
    uint8_t b[RESYNC_ASYNCIP_MAX_LEN];
    double p[RESYNC_P2C_LEN(2)], c[RESYNC_C2P_LEN(2)];
    int k, s, n;
    p[RESYNC_P2C_SEQ] = 1000;
    p[RESYNC_P2C_T_SIM] = 0.1;
    p[RESYNC_P2C_ECHO_SEQ] = 999;
    for (k = 1; k <= 2; k++)
        for (s = 0; s < RESYNC_P2C_PER_DG; s++) p[RESYNC_P2C_DG(k, s)] = 100 * k + s + 0.5;
    n = resync_asyncip_encode(b, sizeof b, 5, 1000, p, RESYNC_P2C_LEN(2));
    if (n < 0 || write_file(out, "c_p2c_2dg.bin", b, (size_t)n) != 0) return -1;

    c[RESYNC_C2P_SEQ] = 7;
    c[RESYNC_C2P_ECHO_SEQ] = 1000;
    for (k = 1; k <= 2; k++) {
        c[RESYNC_C2P_DG(k, RESYNC_C2P_U_F)] = -0.01 * k;
        c[RESYNC_C2P_DG(k, RESYNC_C2P_U_V)] = 0.02 * k;
    }
    c[RESYNC_C2P_MODE(2)] = 1;
    n = resync_asyncip_encode(b, sizeof b, 6, -5, c, RESYNC_C2P_LEN(2));
    if (n < 0 || write_file(out, "c_c2p_2dg.bin", b, (size_t)n) != 0) return -1;
    return 0;
}

int main(int argc, char **argv)
{
    if (argc != 3) {
        fprintf(stderr, "usage: %s GOLDEN_DIR OUT_DIR\n", argv[0]);
        return 2;
    }
    golden(argv[1]);
    malformed();
    slots();
    watchdog();
    CHECK(emit_for_rust(argv[2]) == 0, "writing frames to %s", argv[2]);
    printf("%d passed, %d failed\n", passed, failed);
    return failed == 0 ? 0 : 1;
}
