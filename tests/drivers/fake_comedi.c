/*
 * A simulated Advantech PCI-1711 behind the part of the libcomedi API that drivers/comedi.py uses.
 *
 * Built with `cc -shared -fPIC` by tests/drivers/conftest.py and loaded by the real comedi backend
 * through MAGLEV_LIBCOMEDI, so the tests run the driver's real ctypes code path. The fake checks its
 * arguments like the kernel driver would (EINVAL for a bad subdevice, channel, range, aref or value)
 * and records every call in a log that the tests read back (fake_comedi_log_json), so assertions
 * are made at the library's side of the boundary.
 *
 * Layout as comedi's adv_pci1710 driver presents a PCI-1711: subdevice 0 AI (16 channels, 12 bit,
 * +-10/+-5/+-2.5/+-1.25/+-0.625 V, aref ground or common), 1 AO (2 channels, 12 bit, 0..5/0..10 V),
 * 2 DI (16), 3 DO (16), 4 counter.
 *
 * Control (test side): fake_comedi_reset, fake_comedi_set_ai_code, fake_comedi_set_di,
 * fake_comedi_fail_open, fake_comedi_fail_after, fake_comedi_set_subdevice_type; read-back:
 * fake_comedi_ao_code, fake_comedi_do_bits, fake_comedi_open_count, fake_comedi_log_json.
 */
#include <errno.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef unsigned int lsampl_t;
typedef struct { double min; double max; unsigned int unit; } comedi_range;
typedef struct { unsigned int magic; } comedi_t;

#define N_AI 16
#define N_AO 2
#define N_DIO 16
#define MAXDATA 4095u
#define SDF_READABLE 0x00010000
#define SDF_WRITABLE 0x00020000
#define SDF_GROUND 0x00100000
#define SDF_COMMON 0x00200000

static const comedi_range ai_ranges[] = {
    {-10.0, 10.0, 0}, {-5.0, 5.0, 0}, {-2.5, 2.5, 0}, {-1.25, 1.25, 0}, {-0.625, 0.625, 0}};
static const comedi_range ao_ranges[] = {{0.0, 5.0, 0}, {0.0, 10.0, 0}};
static const comedi_range digital_range = {0.0, 1.0, 2};

static comedi_t device = {0x1711};
static int open_count;
static int last_errno;
static int fail_open_errno;       /* comedi_open fails with this errno (0 = it works) */
static long fail_countdown = -1;  /* successful I/O calls left before failing (-1 = never) */
static int fail_errno;
static int fail_which;            /* 1 = reads fail, 2 = writes fail, 3 = both */
static lsampl_t ai_code[N_AI];
static lsampl_t ao_code[N_AO];
static unsigned int do_bits;
static unsigned int di_bits;
static int di_loopback = 1;       /* DI lines wired to the DO lines */
static int subdevice_types[5];    /* comedi subdevice types: AI, AO, DI, DO, counter */

/* ------------------------------------------------------------------------------ call log */

static char *log_buf;
static size_t log_len, log_cap;

static void log_call(const char *fmt, ...)
{
    char line[256];
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(line, sizeof line, fmt, ap);
    va_end(ap);
    if (n < 0)
        return;
    if (log_len + (size_t)n + 2 > log_cap) {
        size_t cap = log_cap ? 2 * log_cap : 65536;
        while (cap < log_len + (size_t)n + 2)
            cap *= 2;
        char *p = realloc(log_buf, cap);
        if (!p)
            abort();
        log_buf = p;
        log_cap = cap;
    }
    if (log_len)
        log_buf[log_len++] = ',';
    memcpy(log_buf + log_len, line, (size_t)n);
    log_len += (size_t)n;
    log_buf[log_len] = '\0';
}

/* The whole log as a JSON array of objects; valid until the next call into the library. */
const char *fake_comedi_log_json(void)
{
    static char *out;
    free(out);
    out = malloc(log_len + 3);
    if (!out)
        abort();
    out[0] = '[';
    if (log_len)
        memcpy(out + 1, log_buf, log_len);
    out[log_len + 1] = ']';
    out[log_len + 2] = '\0';
    return out;
}

/* ----------------------------------------------------------------------------- control */

__attribute__((constructor)) void fake_comedi_reset(void)
{
    open_count = 0;
    last_errno = 0;
    fail_open_errno = 0;
    fail_countdown = -1;
    fail_errno = 0;
    fail_which = 0;
    for (int i = 0; i < N_AI; i++)
        ai_code[i] = 2048;
    memset(ao_code, 0, sizeof ao_code);
    do_bits = 0;
    di_bits = 0;
    di_loopback = 1;
    const int types[5] = {1, 2, 3, 4, 6};
    memcpy(subdevice_types, types, sizeof types);
    log_len = 0;
    if (log_buf)
        log_buf[0] = '\0';
}

int fake_comedi_set_ai_code(unsigned int chan, lsampl_t code)
{
    if (chan >= N_AI || code > MAXDATA)
        return -1;
    ai_code[chan] = code;
    return 0;
}

void fake_comedi_set_di(unsigned int bits, int loopback)
{
    di_bits = bits & 0xffffu;
    di_loopback = loopback;
}

void fake_comedi_fail_open(int err) { fail_open_errno = err; }

/* Pretend to be another card: subdevice `subd` reports comedi type `type`. */
void fake_comedi_set_subdevice_type(unsigned int subd, int type)
{
    if (subd < 5)
        subdevice_types[subd] = type;
}

/* After `n` more successful I/O calls of the kinds in `which` (1 reads, 2 writes, 3 both), every such
 * call fails with `err`: a card that dies mid-run. */
void fake_comedi_fail_after(long n, int err, int which)
{
    fail_countdown = n;
    fail_errno = err;
    fail_which = which;
}

lsampl_t fake_comedi_ao_code(unsigned int chan) { return chan < N_AO ? ao_code[chan] : 0xffffffffu; }
unsigned int fake_comedi_do_bits(void) { return do_bits; }
int fake_comedi_open_count(void) { return open_count; }

/* ------------------------------------------------------------------------- libcomedi API */

static int fail(int err)
{
    last_errno = err;
    return -1;
}

static int valid(comedi_t *it) { return it == &device && open_count > 0; }

/* 1 if this I/O call must fail now (the countdown of successful calls has run out). */
static int io_fails(int kind)
{
    if (!(fail_which & kind) || fail_countdown < 0)
        return 0;
    if (fail_countdown == 0)
        return 1;
    fail_countdown--;
    return 0;
}

comedi_t *comedi_open(const char *filename)
{
    log_call("{\"fn\":\"comedi_open\",\"file\":\"%s\"}", filename ? filename : "");
    if (fail_open_errno) {
        last_errno = fail_open_errno;
        return NULL;
    }
    open_count++;
    return &device;
}

int comedi_close(comedi_t *it)
{
    log_call("{\"fn\":\"comedi_close\"}");
    if (!valid(it))
        return fail(EBADF);
    open_count--;
    return 0;
}

int comedi_errno(void) { return last_errno; }

const char *comedi_strerror(int err) { return strerror(err); }

const char *comedi_get_board_name(comedi_t *it) { return valid(it) ? "pci1711" : NULL; }

int comedi_get_subdevice_type(comedi_t *it, unsigned int subd)
{
    if (!valid(it))
        return fail(EBADF);
    return subd < 5 ? subdevice_types[subd] : fail(EINVAL);
}

int comedi_get_subdevice_flags(comedi_t *it, unsigned int subd)
{
    if (!valid(it))
        return fail(EBADF);
    switch (subd) {
    case 0: return SDF_READABLE | SDF_GROUND | SDF_COMMON;
    case 1: return SDF_WRITABLE | SDF_GROUND;
    case 2: return SDF_READABLE;
    case 3: return SDF_WRITABLE;
    default: return fail(EINVAL);
    }
}

int comedi_get_n_channels(comedi_t *it, unsigned int subd)
{
    static const int n[] = {N_AI, N_AO, N_DIO, N_DIO};
    if (!valid(it))
        return fail(EBADF);
    return subd < 4 ? n[subd] : fail(EINVAL);
}

lsampl_t comedi_get_maxdata(comedi_t *it, unsigned int subd, unsigned int chan)
{
    static const lsampl_t md[] = {MAXDATA, MAXDATA, 1, 1};
    static const unsigned int n[] = {N_AI, N_AO, N_DIO, N_DIO};
    if (!valid(it) || subd >= 4 || chan >= n[subd]) {
        last_errno = EINVAL;
        return 0;
    }
    return md[subd];
}

int comedi_get_n_ranges(comedi_t *it, unsigned int subd, unsigned int chan)
{
    if (!valid(it))
        return fail(EBADF);
    if (subd == 0 && chan < N_AI)
        return 5;
    if (subd == 1 && chan < N_AO)
        return 2;
    if ((subd == 2 || subd == 3) && chan < N_DIO)
        return 1;
    return fail(EINVAL);
}

comedi_range *comedi_get_range(comedi_t *it, unsigned int subd, unsigned int chan, unsigned int range)
{
    log_call("{\"fn\":\"comedi_get_range\",\"subdevice\":%u,\"channel\":%u,\"range\":%u}", subd, chan, range);
    if (!valid(it)) {
        last_errno = EBADF;
        return NULL;
    }
    if (subd == 0 && chan < N_AI && range < 5)
        return (comedi_range *)&ai_ranges[range];
    if (subd == 1 && chan < N_AO && range < 2)
        return (comedi_range *)&ao_ranges[range];
    if ((subd == 2 || subd == 3) && chan < N_DIO && range == 0)
        return (comedi_range *)&digital_range;
    last_errno = EINVAL;
    return NULL;
}

int comedi_data_read(comedi_t *it, unsigned int subd, unsigned int chan, unsigned int range,
                     unsigned int aref, lsampl_t *data)
{
    int ok = valid(it) && subd == 0 && chan < N_AI && range < 5 && (aref == 0 || aref == 1) && data;
    int err = !valid(it) ? EBADF : (ok ? 0 : EINVAL);
    if (ok && io_fails(1))
        err = fail_errno;
    lsampl_t value = (err == 0) ? ai_code[chan] : 0;
    log_call("{\"fn\":\"comedi_data_read\",\"subdevice\":%u,\"channel\":%u,\"range\":%u,\"aref\":%u,"
             "\"value\":%u,\"result\":%d}", subd, chan, range, aref, value, err ? -1 : 1);
    if (err)
        return fail(err);
    *data = value;
    return 1;
}

int comedi_data_write(comedi_t *it, unsigned int subd, unsigned int chan, unsigned int range,
                      unsigned int aref, lsampl_t data)
{
    int ok = valid(it) && subd == 1 && chan < N_AO && range < 2 && aref == 0 && data <= MAXDATA;
    int err = !valid(it) ? EBADF : (ok ? 0 : EINVAL);
    if (ok && io_fails(2))
        err = fail_errno;
    log_call("{\"fn\":\"comedi_data_write\",\"subdevice\":%u,\"channel\":%u,\"range\":%u,\"aref\":%u,"
             "\"value\":%u,\"result\":%d}", subd, chan, range, aref, data, err ? -1 : 1);
    if (err)
        return fail(err);
    ao_code[chan] = data;
    return 1;
}

int comedi_dio_bitfield2(comedi_t *it, unsigned int subd, unsigned int write_mask, unsigned int *bits,
                         unsigned int base_channel)
{
    int ok = valid(it) && bits && base_channel == 0 && (subd == 3 || (subd == 2 && write_mask == 0));
    int err = !valid(it) ? EBADF : (ok ? 0 : EINVAL);
    if (ok && io_fails(subd == 3 ? 2 : 1))
        err = fail_errno;
    unsigned int in = bits ? *bits : 0;
    if (!err) {
        if (subd == 3)
            do_bits = ((do_bits & ~write_mask) | (in & write_mask)) & 0xffffu;
        *bits = subd == 3 ? do_bits : (di_loopback ? do_bits : di_bits);
    }
    log_call("{\"fn\":\"comedi_dio_bitfield2\",\"subdevice\":%u,\"write_mask\":%u,\"bits_in\":%u,"
             "\"bits_out\":%u,\"result\":%d}", subd, write_mask, in, err ? 0 : *bits, err ? -1 : 0);
    return err ? fail(err) : 0;
}
