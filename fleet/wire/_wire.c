/* The per-sample path of the wire, compiled: what every process does to each sample it
 * sends or receives, without the Python around it (fleet/wire/fast.py wraps it).
 *
 *   sign(secret, key, payload, stamp)    keyed BLAKE2b (RFC 7693), 16 bytes, of
 *                                         key + b"\0" + stamp + payload: the same bytes as
 *                                         hashlib.blake2b(..., key=secret, digest_size=16)
 *   verify(secret, key, payload, att)    att = stamp + signature: the stamp if the signature
 *                                         is the sample's (compared in constant time), else None
 *   Decoder(cls, names, codes, version, type_id)(payload)
 *                                         a message of a fixed-length type (no variable-length
 *                                         field), or None if the payload is not exactly one
 *
 *   Route(decoder, received, topic, cell, counter, secret, key, cell_m, place, rid, limits)(payload, att)
 *                                         Bus._accept of a data sample on one key: signature,
 *                                         decoding, sender and cell against the key, the run's
 *                                         limits, the stamp; None for anything else
 *   drain(sub, out, budget, routes, slow, put[, count])
 *                                         Bus._take: a subscriber's samples through their keys'
 *                                         Routes, or slow(sample) where there is none or it says None
 *   records(buf)                          the records of a manifest, buf holding 32-byte
 *                                         little-endian int64 quadruples: a tuple of 4-tuples of
 *                                         ints, as struct.iter_unpack("<qqqq", buf) gives, with
 *                                         each record seen before given as the same tuple
 *   records_ok(recs, kinds, robots, nodes, max_cell, max_count[, max_every])
 *                                         fleet.wire.limits: True if every manifest record is
 *                                         one _record_ok accepts (and, given max_every, at most
 *                                         that many are EVERY records), False if one is not, None
 *                                         if it cannot tell (a record not a 4-tuple of ints of 64 bits)
 *
 * The decoder accepts a payload only if the Python codec (fleet/wire/messages.py) would: the
 * exact length, the version and type bytes, every f64 finite. On None the caller runs the
 * Python codec, which says what is wrong; so no error text lives here, and a payload this
 * rejects and Python accepts (there should be none: tests/test_fast_wire.py) still decodes.
 * It reads nothing beyond the payload's length, which it checks first; it builds the message
 * as the Python codec's fast path does (object.__new__ and the attributes set without the
 * frozen dataclass's __setattr__). A Route, likewise, accepts a sample only where the Python
 * path would, and gives what it would give; anything else goes to the Python path, which
 * drops it under its cause (tests/test_fast_wire.py holds the two to each other).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#if !PY_LITTLE_ENDIAN
#error "the wire is little-endian and this reads it in place"
#endif

/* ------------------------------------------------------------------ BLAKE2b (RFC 7693) */

#define B2_BLOCK 128
#define B2_KEY_MAX 64
#define TAG_BYTES 16

typedef struct {
    uint64_t h[8];
    uint64_t t;  /* bytes compressed so far (a sample is far below 2^64) */
    uint8_t buf[B2_BLOCK];
    size_t n;    /* bytes in buf */
} b2;

static const uint64_t B2_IV[8] = {
    0x6a09e667f3bcc908ULL, 0xbb67ae8584caa73bULL, 0x3c6ef372fe94f82bULL, 0xa54ff53a5f1d36f1ULL,
    0x510e527fade682d1ULL, 0x9b05688c2b3e6c1fULL, 0x1f83d9abfb41bd6bULL, 0x5be0cd19137e2179ULL,
};

static const uint8_t B2_SIGMA[12][16] = {
    {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15},
    {14, 10, 4, 8, 9, 15, 13, 6, 1, 12, 0, 2, 11, 7, 5, 3},
    {11, 8, 12, 0, 5, 2, 15, 13, 10, 14, 3, 6, 7, 1, 9, 4},
    {7, 9, 3, 1, 13, 12, 11, 14, 2, 6, 5, 10, 4, 0, 15, 8},
    {9, 0, 5, 7, 2, 4, 10, 15, 14, 1, 11, 12, 6, 8, 3, 13},
    {2, 12, 6, 10, 0, 11, 8, 3, 4, 13, 7, 5, 15, 14, 1, 9},
    {12, 5, 1, 15, 14, 13, 4, 10, 0, 7, 6, 3, 9, 2, 8, 11},
    {13, 11, 7, 14, 12, 1, 3, 9, 5, 0, 15, 4, 8, 6, 2, 10},
    {6, 15, 14, 9, 11, 3, 0, 8, 12, 2, 13, 7, 1, 4, 10, 5},
    {10, 2, 8, 4, 7, 6, 1, 5, 15, 11, 9, 14, 3, 12, 13, 0},
    {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15},
    {14, 10, 4, 8, 9, 15, 13, 6, 1, 12, 0, 2, 11, 7, 5, 3},
};

static inline uint64_t rotr(uint64_t x, int n) { return (x >> n) | (x << (64 - n)); }

#define B2_G(a, b, c, d, x, y)          \
    do {                                \
        v[a] = v[a] + v[b] + (x);       \
        v[d] = rotr(v[d] ^ v[a], 32);   \
        v[c] = v[c] + v[d];             \
        v[b] = rotr(v[b] ^ v[c], 24);   \
        v[a] = v[a] + v[b] + (y);       \
        v[d] = rotr(v[d] ^ v[a], 16);   \
        v[c] = v[c] + v[d];             \
        v[b] = rotr(v[b] ^ v[c], 63);   \
    } while (0)

static void b2_compress(b2 *s, int last) {
    uint64_t v[16], m[16];
    memcpy(m, s->buf, B2_BLOCK); /* little-endian words, in place */
    for (int i = 0; i < 8; i++) {
        v[i] = s->h[i];
        v[i + 8] = B2_IV[i];
    }
    v[12] ^= s->t; /* the high word of the counter stays 0 */
    if (last) v[14] = ~v[14];
    for (int r = 0; r < 12; r++) {
        const uint8_t *g = B2_SIGMA[r];
        B2_G(0, 4, 8, 12, m[g[0]], m[g[1]]);
        B2_G(1, 5, 9, 13, m[g[2]], m[g[3]]);
        B2_G(2, 6, 10, 14, m[g[4]], m[g[5]]);
        B2_G(3, 7, 11, 15, m[g[6]], m[g[7]]);
        B2_G(0, 5, 10, 15, m[g[8]], m[g[9]]);
        B2_G(1, 6, 11, 12, m[g[10]], m[g[11]]);
        B2_G(2, 7, 8, 13, m[g[12]], m[g[13]]);
        B2_G(3, 4, 9, 14, m[g[14]], m[g[15]]);
    }
    for (int i = 0; i < 8; i++) s->h[i] ^= v[i] ^ v[i + 8];
}

static void b2_update(b2 *s, const uint8_t *p, size_t len) {
    while (len > 0) {
        if (s->n == B2_BLOCK) { /* a full buffer is compressed only once more data comes */
            s->t += B2_BLOCK;
            b2_compress(s, 0);
            s->n = 0;
        }
        size_t k = B2_BLOCK - s->n < len ? B2_BLOCK - s->n : len;
        memcpy(s->buf + s->n, p, k);
        s->n += k;
        p += k;
        len -= k;
    }
}

static void b2_init(b2 *s, const uint8_t *key, size_t keylen, size_t outlen) {
    memcpy(s->h, B2_IV, sizeof s->h);
    s->h[0] ^= 0x01010000ULL ^ ((uint64_t)keylen << 8) ^ (uint64_t)outlen;
    s->t = 0;
    s->n = 0;
    if (keylen > 0) { /* the key, zero-padded, is the first block */
        uint8_t block[B2_BLOCK] = {0};
        memcpy(block, key, keylen);
        b2_update(s, block, B2_BLOCK);
    }
}

static void b2_final(b2 *s, uint8_t *out, size_t outlen) {
    s->t += s->n;
    memset(s->buf + s->n, 0, B2_BLOCK - s->n);
    b2_compress(s, 1);
    memcpy(out, s->h, outlen); /* little-endian words */
}

/* the signature of a sample (fleet/runtime/transport.py sign) */
static void tag_of(const Py_buffer *secret, const Py_buffer *key, const uint8_t *stamp, size_t stamp_len,
                   const Py_buffer *payload, uint8_t *out) {
    static const uint8_t zero = 0;
    b2 s;
    b2_init(&s, secret->buf, (size_t)secret->len, TAG_BYTES);
    b2_update(&s, key->buf, (size_t)key->len);
    b2_update(&s, &zero, 1);
    b2_update(&s, stamp, stamp_len);
    b2_update(&s, payload->buf, (size_t)payload->len);
    b2_final(&s, out, TAG_BYTES);
}

static int secret_ok(const Py_buffer *secret) {
    if (secret->len > B2_KEY_MAX) {
        PyErr_Format(PyExc_ValueError, "a secret of %zd bytes (at most %d)", secret->len, B2_KEY_MAX);
        return 0;
    }
    return 1;
}

static PyObject *sign(PyObject *self, PyObject *args) {
    Py_buffer secret, key, payload, stamp;
    if (!PyArg_ParseTuple(args, "y*y*y*y*:sign", &secret, &key, &payload, &stamp)) return NULL;
    PyObject *res = NULL;
    if (secret_ok(&secret)) {
        uint8_t tag[TAG_BYTES];
        tag_of(&secret, &key, stamp.buf, (size_t)stamp.len, &payload, tag);
        res = PyBytes_FromStringAndSize((const char *)tag, TAG_BYTES);
    }
    PyBuffer_Release(&secret);
    PyBuffer_Release(&key);
    PyBuffer_Release(&stamp);
    PyBuffer_Release(&payload);
    return res;
}

static PyObject *verify(PyObject *self, PyObject *args) {
    Py_buffer secret, key, payload, att;
    if (!PyArg_ParseTuple(args, "y*y*y*y*:verify", &secret, &key, &payload, &att)) return NULL;
    PyObject *res = NULL;
    if (secret_ok(&secret)) {
        if (att.len < TAG_BYTES) {
            res = Py_NewRef(Py_None);
        } else {
            size_t stamp_len = (size_t)att.len - TAG_BYTES;
            const uint8_t *a = att.buf;
            uint8_t tag[TAG_BYTES], diff = 0;
            tag_of(&secret, &key, a, stamp_len, &payload, tag);
            for (int i = 0; i < TAG_BYTES; i++) diff |= tag[i] ^ a[stamp_len + i]; /* constant time */
            res = diff ? Py_NewRef(Py_None) : PyBytes_FromStringAndSize((const char *)a, (Py_ssize_t)stamp_len);
        }
    }
    PyBuffer_Release(&secret);
    PyBuffer_Release(&key);
    PyBuffer_Release(&payload);
    PyBuffer_Release(&att);
    return res;
}

/* ------------------------------------------------------------------ the decoder */

#define MAX_FIELDS 64

typedef struct {
    PyObject_HEAD
    PyTypeObject *cls;
    PyObject *names; /* tuple of str, one per field */
    char codes[MAX_FIELDS]; /* 'd' f64, 'q' i64, '?' u8 */
    Py_ssize_t nfields, size;
    int version, type_id;
} Decoder;

static int Decoder_init(Decoder *self, PyObject *args, PyObject *kw) {
    PyObject *cls, *names;
    const char *codes;
    Py_ssize_t ncodes;
    int version, type_id;
    if (!PyArg_ParseTuple(args, "O!O!s#ii:Decoder", &PyType_Type, &cls, &PyTuple_Type, &names, &codes, &ncodes, &version,
                          &type_id))
        return -1;
    if (ncodes != PyTuple_GET_SIZE(names) || ncodes > MAX_FIELDS) {
        PyErr_SetString(PyExc_ValueError, "one code per field name, at most 64");
        return -1;
    }
    Py_ssize_t size = 2;
    for (Py_ssize_t i = 0; i < ncodes; i++) {
        if (!PyUnicode_Check(PyTuple_GET_ITEM(names, i))) {
            PyErr_SetString(PyExc_TypeError, "field names are str");
            return -1;
        }
        switch (codes[i]) {
        case 'd': case 'q': size += 8; break;
        case '?': size += 1; break;
        default: PyErr_Format(PyExc_ValueError, "field code %c (expected d, q or ?)", codes[i]); return -1;
        }
        self->codes[i] = codes[i];
    }
    if (version < 0 || version > 255 || type_id < 0 || type_id > 255) {
        PyErr_SetString(PyExc_ValueError, "version and type id are bytes");
        return -1;
    }
    Py_XSETREF(self->cls, (PyTypeObject *)Py_NewRef(cls));
    Py_XSETREF(self->names, Py_NewRef(names));
    self->nfields = ncodes;
    self->size = size;
    self->version = version;
    self->type_id = type_id;
    return 0;
}

/* The message in payload p (len bytes), a new reference; Py_None (a new reference) if it is not
 * exactly one message of the decoder's type; NULL with an exception set on failure. */
static PyObject *decode_raw(Decoder *self, const uint8_t *p, Py_ssize_t len) {
    if (len != self->size || p[0] != self->version || p[1] != self->type_id) Py_RETURN_NONE;
    /* every float checked before anything is built */
    Py_ssize_t off = 2;
    for (Py_ssize_t i = 0; i < self->nfields; i++) {
        if (self->codes[i] == 'd') {
            double x;
            memcpy(&x, p + off, 8);
            if (!isfinite(x)) Py_RETURN_NONE;
        }
        off += self->codes[i] == '?' ? 1 : 8;
    }
    PyObject *empty = PyTuple_New(0);
    if (empty == NULL) return NULL;
    PyObject *msg = PyBaseObject_Type.tp_new(self->cls, empty, NULL); /* object.__new__(cls) */
    Py_DECREF(empty);
    if (msg == NULL) return NULL;
    off = 2;
    for (Py_ssize_t i = 0; i < self->nfields; i++) {
        PyObject *v;
        if (self->codes[i] == 'd') {
            double x;
            memcpy(&x, p + off, 8);
            v = PyFloat_FromDouble(x);
            off += 8;
        } else if (self->codes[i] == 'q') {
            int64_t n;
            memcpy(&n, p + off, 8);
            v = PyLong_FromLongLong((long long)n);
            off += 8;
        } else {
            v = Py_NewRef(p[off] ? Py_True : Py_False); /* struct's '?': any byte but 0 is True */
            off += 1;
        }
        if (v == NULL || PyObject_GenericSetAttr(msg, PyTuple_GET_ITEM(self->names, i), v) < 0) {
            Py_XDECREF(v);
            Py_DECREF(msg);
            return NULL;
        }
        Py_DECREF(v);
    }
    return msg;
}

static PyObject *Decoder_call(Decoder *self, PyObject *args, PyObject *kw) {
    PyObject *data;
    if (!PyArg_ParseTuple(args, "O:Decoder", &data)) return NULL;
    if (self->cls == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "Decoder not initialised");
        return NULL;
    }
    if (!PyBytes_Check(data)) Py_RETURN_NONE;
    return decode_raw(self, (const uint8_t *)PyBytes_AS_STRING(data), PyBytes_GET_SIZE(data));
}

/* The byte offset in the payload of field `name` (its code must be `code`); -1 if the type has
 * no such field; -2 with an exception set if it has one of another code. */
static Py_ssize_t field_offset(Decoder *d, const char *name, char code) {
    Py_ssize_t off = 2;
    for (Py_ssize_t i = 0; i < d->nfields; i++) {
        if (PyUnicode_CompareWithASCIIString(PyTuple_GET_ITEM(d->names, i), name) == 0) {
            if (d->codes[i] != code) {
                PyErr_Format(PyExc_ValueError, "field %s is not of code %c", name, code);
                return -2;
            }
            return off;
        }
        off += d->codes[i] == '?' ? 1 : 8;
    }
    return -1;
}

static int Decoder_traverse(Decoder *self, visitproc visit, void *arg) {
    Py_VISIT(self->cls);
    Py_VISIT(self->names);
    return 0;
}

static int Decoder_clear(Decoder *self) {
    Py_CLEAR(self->cls);
    Py_CLEAR(self->names);
    return 0;
}

static void Decoder_dealloc(Decoder *self) {
    PyObject_GC_UnTrack(self);
    Decoder_clear(self);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *Decoder_get_size(Decoder *self, void *closure) { return PyLong_FromSsize_t(self->size); }

static PyGetSetDef Decoder_getset[] = {
    {"size", (getter)Decoder_get_size, NULL, "the payload's length in bytes", NULL},
    {NULL},
};

static PyTypeObject DecoderType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "fleet.wire._wire.Decoder",
    .tp_doc = "Decoder(cls, names, codes, version, type_id)(payload): a message of a fixed-length type, or None.",
    .tp_basicsize = sizeof(Decoder),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Decoder_init,
    .tp_call = (ternaryfunc)Decoder_call,
    .tp_traverse = (traverseproc)Decoder_traverse,
    .tp_clear = (inquiry)Decoder_clear,
    .tp_dealloc = (destructor)Decoder_dealloc,
    .tp_getset = Decoder_getset,
};

/* ------------------------------------------------------------------ the receiving path */

#define STAMP_BYTES 8
#define CELL_LIMIT 32767 /* fleet.wire.cellid.CELL_LIMIT */
#define TICK_SLACK 1     /* fleet.wire.limits.TICK_SLACK */

static PyObject *s_try_recv, *s_key_expr, *s_kind, *s_payload, *s_attachment, *s_to_bytes, *s_empty, *s_one;

typedef struct {
    PyObject_HEAD
    Decoder *decoder;
    PyTypeObject *received;                     /* a tuple subclass: (topic, msg, stamp, cell) */
    PyObject *topic, *cell, *counter, *secret, *key, *nodes;
    PyObject *first; /* called (no arguments) on the first sample accepted, then dropped; NULL: none */
    double cell_m;
    Py_ssize_t off_x, off_y, off_rid, off_tick, off_node; /* payload offsets; -1: not checked */
    int64_t cx, cy, rid, robots, ticks;
    int check_rid, limits;
} Route;

static int Route_init(Route *self, PyObject *args, PyObject *kw) {
    PyObject *decoder, *received, *topic, *cell, *counter, *secret, *key, *place, *rid, *limits, *first = Py_None;
    double cell_m;
    if (!PyArg_ParseTuple(args, "O!O!UOO!OSdOOO|O:Route", &DecoderType, &decoder, &PyType_Type, &received, &topic, &cell,
                          &PyDict_Type, &counter, &secret, &key, &cell_m, &place, &rid, &limits, &first))
        return -1;
    if (first != Py_None && !PyCallable_Check(first)) {
        PyErr_SetString(PyExc_TypeError, "first: a callable or None");
        return -1;
    }
    Decoder *d = (Decoder *)decoder;
    if (d->cls == NULL || !PyType_IsSubtype((PyTypeObject *)received, &PyTuple_Type)) {
        PyErr_SetString(PyExc_TypeError, "an initialised Decoder and a tuple subclass");
        return -1;
    }
    if (secret != Py_None && (!PyBytes_Check(secret) || PyBytes_GET_SIZE(secret) > B2_KEY_MAX)) {
        PyErr_SetString(PyExc_ValueError, "the secret: bytes of at most 64, or None");
        return -1;
    }
    self->off_x = self->off_y = -1;
    if (cell != Py_None) { /* the key's cell, which the place fields must give */
        const char *xn, *yn;
        if (!PyArg_ParseTuple(cell, "LL", &self->cx, &self->cy) || !PyArg_ParseTuple(place, "ss", &xn, &yn)) return -1;
        if (!(cell_m > 0)) {
            PyErr_SetString(PyExc_ValueError, "a cell needs cell_m > 0");
            return -1;
        }
        if ((self->off_x = field_offset(d, xn, 'd')) < 0 || (self->off_y = field_offset(d, yn, 'd')) < 0) {
            if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "no such place field");
            return -1;
        }
    }
    self->check_rid = rid != Py_None;
    if (self->check_rid) { /* the robot id the key names, which the message must carry */
        self->rid = PyLong_AsLongLong(rid);
        if (self->rid == -1 && PyErr_Occurred()) return -1;
        if ((self->off_rid = field_offset(d, "robot_id", 'q')) < 0) {
            if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "no robot_id field");
            return -1;
        }
    } else if ((self->off_rid = field_offset(d, "robot_id", 'q')) == -2) {
        return -1;
    }
    self->limits = limits != Py_None;
    PyObject *nodes = Py_None;
    if (self->limits) {
        if (!PyArg_ParseTuple(limits, "LLO!", &self->robots, &self->ticks, &PyFrozenSet_Type, &nodes)) return -1;
        if ((self->off_tick = field_offset(d, "tick", 'q')) == -2 || (self->off_node = field_offset(d, "node", 'q')) == -2)
            return -1;
    } else {
        self->off_tick = self->off_node = -1;
    }
    self->cell_m = cell_m;
    Py_XSETREF(self->decoder, (Decoder *)Py_NewRef(decoder));
    Py_XSETREF(self->received, (PyTypeObject *)Py_NewRef(received));
    Py_XSETREF(self->topic, Py_NewRef(topic));
    Py_XSETREF(self->cell, Py_NewRef(cell));
    Py_XSETREF(self->counter, Py_NewRef(counter));
    Py_XSETREF(self->secret, Py_NewRef(secret));
    Py_XSETREF(self->key, Py_NewRef(key));
    Py_XSETREF(self->nodes, Py_NewRef(nodes));
    Py_XSETREF(self->first, first == Py_None ? NULL : Py_NewRef(first));
    return 0;
}

static inline int64_t read_i64(const uint8_t *p, Py_ssize_t off) {
    int64_t n;
    memcpy(&n, p + off, 8);
    return n;
}

/* fleet.sim.cells.cell_of, one coordinate: floor(v / cell_m) clipped to +-CELL_LIMIT (an infinite
 * quotient too); 0 for a NaN one (the caller then leaves the sample to the Python path) */
static inline int cell_index(double v, double cell_m, int64_t *out) {
    double q = floor(v / cell_m);
    if (q != q) return 0;
    *out = q > CELL_LIMIT ? CELL_LIMIT : q < -CELL_LIMIT ? -CELL_LIMIT : (int64_t)q;
    return 1;
}

/* What fleet.runtime.transport.Bus._accept returns for a data sample on this route's key, a new
 * reference; Py_None (a new reference) for anything but a sample that passes every check (the
 * caller then runs the Python path, which says why); NULL with an exception on failure. */
static PyObject *route_accept(Route *self, PyObject *payload, PyObject *att) {
    if (self->decoder == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "Route not initialised");
        return NULL;
    }
    if (!PyBytes_Check(payload) || !PyBytes_Check(att)) Py_RETURN_NONE;
    const uint8_t *p = (const uint8_t *)PyBytes_AS_STRING(payload), *a = (const uint8_t *)PyBytes_AS_STRING(att);
    Py_ssize_t plen = PyBytes_GET_SIZE(payload), alen = PyBytes_GET_SIZE(att);
    if (plen != self->decoder->size) Py_RETURN_NONE;
    if (self->secret != Py_None) { /* a stamp, then its signature */
        if (alen != STAMP_BYTES + TAG_BYTES) Py_RETURN_NONE;
        Py_buffer sec = {.buf = PyBytes_AS_STRING(self->secret), .len = PyBytes_GET_SIZE(self->secret)};
        Py_buffer key = {.buf = PyBytes_AS_STRING(self->key), .len = PyBytes_GET_SIZE(self->key)};
        Py_buffer pl = {.buf = (void *)p, .len = plen};
        uint8_t tag[TAG_BYTES], diff = 0;
        tag_of(&sec, &key, a, STAMP_BYTES, &pl, tag);
        for (int i = 0; i < TAG_BYTES; i++) diff |= tag[i] ^ a[STAMP_BYTES + i]; /* constant time */
        if (diff) Py_RETURN_NONE;
    } else if (alen != STAMP_BYTES && alen != STAMP_BYTES + TAG_BYTES) { /* a signed one read unchecked */
        Py_RETURN_NONE;
    }
    int64_t stamp = read_i64(a, 0);
    if (self->check_rid && read_i64(p, self->off_rid) != self->rid) Py_RETURN_NONE;
    if (self->off_x >= 0) {
        double x, y;
        int64_t i, j;
        memcpy(&x, p + self->off_x, 8);
        memcpy(&y, p + self->off_y, 8);
        if (!cell_index(x, self->cell_m, &i) || !cell_index(y, self->cell_m, &j) || i != self->cx || j != self->cy)
            Py_RETURN_NONE;
    }
    if (self->limits) {
        if (self->off_rid >= 0) {
            int64_t r = read_i64(p, self->off_rid);
            if (r < 0 || r >= self->robots) Py_RETURN_NONE;
        }
        if (self->off_tick >= 0) {
            int64_t k = read_i64(p, self->off_tick);
            if (k < -1 || k > self->ticks + TICK_SLACK) Py_RETURN_NONE;
        }
        if (stamp < -1 || stamp > self->ticks + TICK_SLACK) Py_RETURN_NONE;
        if (self->off_node >= 0) {
            PyObject *n = PyLong_FromLongLong((long long)read_i64(p, self->off_node));
            if (n == NULL) return NULL;
            int in = PySet_Contains(self->nodes, n);
            Py_DECREF(n);
            if (in < 0) return NULL;
            if (!in) Py_RETURN_NONE;
        }
    }
    PyObject *msg = decode_raw(self->decoder, p, plen);
    if (msg == NULL || msg == Py_None) return msg;
    PyObject *st = PyLong_FromLongLong((long long)stamp);
    PyObject *got = st == NULL ? NULL : self->received->tp_alloc(self->received, 4);
    if (got == NULL) {
        Py_DECREF(msg);
        Py_XDECREF(st);
        return NULL;
    }
    PyTuple_SET_ITEM(got, 0, Py_NewRef(self->topic));
    PyTuple_SET_ITEM(got, 1, msg);
    PyTuple_SET_ITEM(got, 2, st);
    PyTuple_SET_ITEM(got, 3, Py_NewRef(self->cell));
    /* counter[topic] += 1 */
    PyObject *n = PyDict_GetItemWithError(self->counter, self->topic);
    PyObject *n1 = n == NULL ? (PyErr_Occurred() ? NULL : PyLong_FromLong(1)) : PyNumber_Add(n, s_one);
    if (n1 == NULL || PyDict_SetItem(self->counter, self->topic, n1) < 0) {
        Py_XDECREF(n1);
        Py_DECREF(got);
        return NULL;
    }
    Py_DECREF(n1);
    if (self->first != NULL) { /* the key's first accepted sample */
        PyObject *f = self->first, *r;
        self->first = NULL;
        r = PyObject_CallNoArgs(f);
        Py_DECREF(f);
        if (r == NULL) {
            Py_DECREF(got);
            return NULL;
        }
        Py_DECREF(r);
    }
    return got;
}

static PyObject *Route_call(Route *self, PyObject *args, PyObject *kw) {
    PyObject *payload, *att;
    if (!PyArg_ParseTuple(args, "OO:Route", &payload, &att)) return NULL;
    return route_accept(self, payload, att);
}

static int Route_traverse(Route *self, visitproc visit, void *arg) {
    Py_VISIT(self->decoder);
    Py_VISIT(self->received);
    Py_VISIT(self->topic);
    Py_VISIT(self->cell);
    Py_VISIT(self->counter);
    Py_VISIT(self->secret);
    Py_VISIT(self->key);
    Py_VISIT(self->nodes);
    Py_VISIT(self->first);
    return 0;
}

static int Route_clear(Route *self) {
    Py_CLEAR(self->decoder);
    Py_CLEAR(self->received);
    Py_CLEAR(self->topic);
    Py_CLEAR(self->cell);
    Py_CLEAR(self->counter);
    Py_CLEAR(self->secret);
    Py_CLEAR(self->key);
    Py_CLEAR(self->nodes);
    Py_CLEAR(self->first);
    return 0;
}

static void Route_dealloc(Route *self) {
    PyObject_GC_UnTrack(self);
    Route_clear(self);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyTypeObject RouteType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "fleet.wire._wire.Route",
    .tp_doc = "Route(decoder, received, topic, cell, counter, secret, key, cell_m, place, rid, limits[, first])(payload, att):\n"
              "Bus._accept of a data sample on one key, or None (then the Python path decides); first(): called once, on\n"
              "the first sample it accepts.",
    .tp_basicsize = sizeof(Route),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Route_init,
    .tp_call = (ternaryfunc)Route_call,
    .tp_traverse = (traverseproc)Route_traverse,
    .tp_clear = (inquiry)Route_clear,
    .tp_dealloc = (destructor)Route_dealloc,
};


/* One sample through its key's route: a new reference to what it gives, Py_None if the sample's
 * key has no compiled route yet (or the route refused it), NULL on failure. */
static PyObject *accept_one(PyObject *sample, PyObject *routes, PyObject *put) {
    PyObject *ke = PyObject_GetAttr(sample, s_key_expr);
    if (ke == NULL) { /* not a zenoh.Sample (a test's stand-in): the Python path's */
        if (!PyErr_ExceptionMatches(PyExc_AttributeError)) return NULL;
        PyErr_Clear();
        Py_RETURN_NONE;
    }
    PyObject *ks = PyObject_Str(ke);
    Py_DECREF(ke);
    if (ks == NULL) return NULL;
    PyObject *r = PyDict_GetItemWithError(routes, ks); /* borrowed */
    Py_DECREF(ks);
    if (r == NULL) return PyErr_Occurred() ? NULL : Py_NewRef(Py_None);
    if (!PyTuple_Check(r) || PyTuple_GET_SIZE(r) < 5 || Py_TYPE(PyTuple_GET_ITEM(r, 4)) != &RouteType)
        Py_RETURN_NONE;
    Route *route = (Route *)PyTuple_GET_ITEM(r, 4);
    Py_INCREF(route); /* the dict may change under the calls below */
    PyObject *got = NULL, *kind = NULL, *pl = NULL, *plb = NULL, *at = NULL, *atb = NULL;
    if ((kind = PyObject_GetAttr(sample, s_kind)) == NULL) goto done;
    int eq = PyObject_RichCompareBool(kind, put, Py_EQ);
    if (eq < 0) goto done;
    if (!eq) {
        got = Py_NewRef(Py_None);
        goto done;
    }
    if ((pl = PyObject_GetAttr(sample, s_payload)) == NULL || (plb = PyObject_CallMethodNoArgs(pl, s_to_bytes)) == NULL)
        goto done;
    if ((at = PyObject_GetAttr(sample, s_attachment)) == NULL) goto done;
    atb = at == Py_None ? Py_NewRef(s_empty) : PyObject_CallMethodNoArgs(at, s_to_bytes);
    if (atb == NULL) goto done;
    got = route_accept(route, plb, atb);
done:
    Py_DECREF(route);
    Py_XDECREF(kind);
    Py_XDECREF(pl);
    Py_XDECREF(plb);
    Py_XDECREF(at);
    Py_XDECREF(atb);
    return got;
}

/* drain(sub, out, budget, routes, slow, put[, count]): Bus._take. Every sample sub.try_recv() gives
 * (with count >= 0: sub is a callable, called count times for the samples, a queue's get_nowait
 * and its size), until out holds budget items (budget < 0: no limit), goes through its key's
 * Route in routes (key -> a tuple whose item 4 is it), or, where there is none or it refuses the
 * sample, slow(sample); what is not None is appended to out. */
static PyObject *drain(PyObject *self, PyObject *args) {
    PyObject *sub, *out, *routes, *slow, *put;
    Py_ssize_t budget, count = -1;
    if (!PyArg_ParseTuple(args, "OO!nO!OO|n:drain", &sub, &PyList_Type, &out, &budget, &PyDict_Type, &routes, &slow, &put,
                          &count))
        return NULL;
    const int counted = count >= 0;
    while (budget < 0 || PyList_GET_SIZE(out) < budget) {
        if (counted && count-- == 0) break;
        PyObject *sample = counted ? PyObject_CallNoArgs(sub) : PyObject_CallMethodNoArgs(sub, s_try_recv);
        if (sample == NULL) return NULL;
        if (sample == Py_None) {
            Py_DECREF(sample);
            break;
        }
        PyObject *got = accept_one(sample, routes, put);
        if (got == Py_None) {
            Py_DECREF(got);
            got = PyObject_CallOneArg(slow, sample);
        }
        Py_DECREF(sample);
        if (got == NULL) return NULL;
        int rc = got == Py_None ? 0 : PyList_Append(out, got);
        Py_DECREF(got);
        if (rc < 0) return NULL;
    }
    Py_RETURN_NONE;
}

/* ------------------------------------------------------------------ manifest records */

/* A lockstep tick's manifest lists hundreds of records, nearly all of them the same as the
 * tick before (every robot's truth and telemetry, a simulator state in the cell it was in):
 * decoded afresh they were hundreds of new tuples a tick in every node. Each distinct record
 * is kept here once, in an open-addressing table emptied when half full. */
#define REC_BYTES 32
#define REC_CAP 4096
typedef struct {
    long long k[4];
    PyObject *t; /* the record's tuple; NULL: a free slot */
} rec_slot;
static rec_slot rec_table[REC_CAP];
static Py_ssize_t rec_used = 0;

static void rec_clear(void) {
    for (Py_ssize_t i = 0; i < REC_CAP; i++) Py_CLEAR(rec_table[i].t);
    rec_used = 0;
}

static size_t rec_slot_of(const long long *k) {
    uint64_t h = 0x9E3779B97F4A7C15ULL;
    for (int j = 0; j < 4; j++) {
        h ^= (uint64_t)k[j];
        h *= 0xBF58476D1CE4E5B9ULL;
        h ^= h >> 31;
    }
    return (size_t)(h & (REC_CAP - 1));
}

static PyObject *records(PyObject *self, PyObject *args) {
    Py_buffer b;
    if (!PyArg_ParseTuple(args, "y*", &b)) return NULL;
    if (b.len % REC_BYTES) {
        PyBuffer_Release(&b);
        PyErr_SetString(PyExc_ValueError, "records: the buffer is not a whole number of records");
        return NULL;
    }
    Py_ssize_t n = b.len / REC_BYTES;
    PyObject *out = PyTuple_New(n);
    if (out == NULL) {
        PyBuffer_Release(&b);
        return NULL;
    }
    const uint8_t *p = (const uint8_t *)b.buf;
    for (Py_ssize_t i = 0; i < n; i++) {
        long long k[4];
        memcpy(k, p + i * REC_BYTES, REC_BYTES); /* the wire is little-endian, as this host is */
        size_t j = rec_slot_of(k);
        while (rec_table[j].t != NULL && memcmp(rec_table[j].k, k, REC_BYTES) != 0) j = (j + 1) & (REC_CAP - 1);
        PyObject *t = rec_table[j].t;
        if (t == NULL) {
            t = Py_BuildValue("(LLLL)", k[0], k[1], k[2], k[3]);
            if (t == NULL) {
                Py_DECREF(out);
                PyBuffer_Release(&b);
                return NULL;
            }
            if (rec_used >= REC_CAP / 2) { /* the tuples already in out keep their references */
                rec_clear();
                j = rec_slot_of(k);
            }
            memcpy(rec_table[j].k, k, REC_BYTES);
            rec_table[j].t = Py_NewRef(t);
            rec_used++;
        } else {
            Py_INCREF(t);
        }
        PyTuple_SET_ITEM(out, i, t);
    }
    PyBuffer_Release(&b);
    return out;
}

/* fleet.wire.limits._record_ok over a whole manifest in one pass, without hashing a record:
 * kinds[t] for a type id t < 256 is 0 (no such type), 1 (a topic without an id: the id must
 * be -1), 2 (keyed by a robot id: 0 <= id < robots, or EVERY) or 3 (keyed by a node id: in
 * nodes); a cell is -1 or in [0, max_cell]; a count in [-max_count, max_count] (one beside an
 * EVERY record may say fewer). */
#define EVERY (-2) /* fleet.wire.runtime.EVERY: a record for every robot id of the run */

static PyObject *records_ok(PyObject *self, PyObject *args) {
    PyObject *recs, *nodes;
    Py_buffer kinds;
    long long robots, max_cell, max_count, max_every = -1, every = 0;
    if (!PyArg_ParseTuple(args, "O!y*LOLL|L", &PyTuple_Type, &recs, &kinds, &robots, &nodes, &max_cell, &max_count,
                          &max_every))
        return NULL;
    PyObject *verdict = Py_True;
    if (kinds.len != 256 || !PyAnySet_Check(nodes)) {
        PyBuffer_Release(&kinds);
        PyErr_SetString(PyExc_ValueError, "records_ok: kinds must be 256 bytes and nodes a set");
        return NULL;
    }
    const uint8_t *kind = (const uint8_t *)kinds.buf;
    Py_ssize_t n = PyTuple_GET_SIZE(recs);
    for (Py_ssize_t i = 0; i < n && verdict == Py_True; i++) {
        PyObject *rec = PyTuple_GET_ITEM(recs, i);
        if (!PyTuple_CheckExact(rec) || PyTuple_GET_SIZE(rec) != 4) {
            verdict = Py_None;
            break;
        }
        long long v[4];
        for (int j = 0; j < 4; j++) {
            PyObject *x = PyTuple_GET_ITEM(rec, j);
            int overflow = 0;
            v[j] = PyLong_CheckExact(x) ? PyLong_AsLongLongAndOverflow(x, &overflow) : -1;
            if (!PyLong_CheckExact(x) || overflow) {
                verdict = Py_None;
                break;
            }
        }
        if (verdict != Py_True) break;
        long long t = v[0], r = v[1], cell = v[2], count = v[3];
        int k = (t >= 0 && t < 256) ? kind[t] : 0;
        if (k == 0 || (k == 1 && r != -1) || (k == 2 && !((r >= 0 && r < robots) || r == EVERY))) {
            verdict = Py_False;
        } else if (k == 3) {
            int in = PySet_Contains(nodes, PyTuple_GET_ITEM(rec, 1));
            if (in < 0) {
                PyBuffer_Release(&kinds);
                return NULL;
            }
            if (!in) verdict = Py_False;
        }
        if (verdict == Py_True && ((cell != -1 && !(cell >= 0 && cell <= max_cell)) || !(count >= -max_count && count <= max_count)))
            verdict = Py_False;
        if (verdict == Py_True && r == EVERY && max_every >= 0 && ++every > max_every) verdict = Py_False;
    }
    PyBuffer_Release(&kinds);
    return Py_NewRef(verdict);
}

/* ------------------------------------------------------------------ the module */

static PyMethodDef methods[] = {
    {"sign", sign, METH_VARARGS, "sign(secret, key, payload, stamp): the sample's 16-byte keyed BLAKE2b signature."},
    {"verify", verify, METH_VARARGS,
     "verify(secret, key, payload, att): att without its signature if that is the sample's, else None."},
    {"records", records, METH_VARARGS,
     "records(buf): the 4-tuples of ints of buf's 32-byte records, each record seen before as the same tuple."},
    {"records_ok", records_ok, METH_VARARGS,
     "records_ok(recs, kinds, robots, nodes, max_cell, max_count[, max_every]): every manifest record good (True), one not (False), cannot tell (None)."},
    {"drain", drain, METH_VARARGS,
     "drain(sub, out, budget, routes, slow, put[, count]): Bus._take, each sample through its key's Route or slow(sample)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_wire", "The per-sample path of the wire, compiled.", -1, methods};

PyMODINIT_FUNC PyInit__wire(void) {
    if (PyType_Ready(&DecoderType) < 0 || PyType_Ready(&RouteType) < 0) return NULL;
    if ((s_try_recv = PyUnicode_InternFromString("try_recv")) == NULL ||
        (s_key_expr = PyUnicode_InternFromString("key_expr")) == NULL ||
        (s_kind = PyUnicode_InternFromString("kind")) == NULL ||
        (s_payload = PyUnicode_InternFromString("payload")) == NULL ||
        (s_attachment = PyUnicode_InternFromString("attachment")) == NULL ||
        (s_to_bytes = PyUnicode_InternFromString("to_bytes")) == NULL ||
        (s_empty = PyBytes_FromStringAndSize(NULL, 0)) == NULL || (s_one = PyLong_FromLong(1)) == NULL)
        return NULL;
    PyObject *mod = PyModule_Create(&module);
    if (mod == NULL) return NULL;
    if (PyModule_AddObjectRef(mod, "Decoder", (PyObject *)&DecoderType) < 0 ||
        PyModule_AddObjectRef(mod, "Route", (PyObject *)&RouteType) < 0 ||
        PyModule_AddIntConstant(mod, "TAG_BYTES", TAG_BYTES) < 0) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
