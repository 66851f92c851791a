// gazesel.vision._shape: dlib's shape predictor (Kazemi and Sullivan's cascade of regression
// trees) on dlib's own model file, with dlib's arithmetic, faster.
//
// The model file is dlib's serialized `shape_predictor` (dlib/image_processing/shape_predictor.h):
//   int version (1), matrix<float,0,1> initial_shape,
//   vector<vector<regression_tree>> forests (a tree: vector of splits {unsigned long idx1, idx2;
//   float thresh}, then vector<matrix<float,0,1>> leaf_values),
//   vector<vector<unsigned long>> anchor_idx, vector<vector<vector<float,2>>> deltas.
// dlib's encodings (dlib/serialize.h): an integer is a control byte (bit 0x80: negative, low 4
// bits: how many bytes follow) and that many little-endian bytes of its magnitude; a float is the
// integers mantissa (int64) and exponent (int16) of mantissa * 2^exponent (dlib/float_details.h;
// exponents 32000-32002 mean inf, -inf, NaN); a vector is its size then its elements; a matrix is
// its rows and columns (negated in dlib's current format) then its entries row by row. Every read
// is bounds-checked and every index is checked against what it indexes, so a malformed file is a
// ValueError, never a crash.
//
// The prediction is dlib's shape_predictor::operator() operation for operation, so its points are
// dlib's (tests/test_vision_shape.py measures that against dlib itself):
//   - per cascade, the similarity transform from the initial shape to the current one (dlib's
//     find_similarity_transform, Umeyama's least squares; here its closed form for 2-D, computed in
//     double and rounded to float like dlib's matrix_cast<float>);
//   - each feature pixel: float (tform * delta) + anchor point, mapped to the image by the box's
//     transform (unit square -> box corners, in double), rounded as dlib rounds (floor(v + 0.5));
//     its value the integer mean of R, G and B (dlib's get_pixel_intensity), 0 outside the image;
//   - each tree: node i goes to 2i+1 when f[idx1] - f[idx2] > thresh, else to 2i+2; the leaf's
//     vector is added to the shape in tree order, in float32.
// Where it differs from dlib is the order of memory accesses: per cascade it first walks all the
// trees (their splits are small and stored compactly, 8 bytes each), then adds the leaves while
// prefetching those several trees ahead, so the ~65 MB of leaves (far beyond any cache; kept in 2 MB
// pages where Linux offers them, so that the reads do not miss the TLB too) stream in parallel
// instead of one cache miss at a time. Prediction touches no Python object and runs
// without the GIL.

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <new>
#include <string>
#include <vector>

#if defined(__unix__) || defined(__APPLE__)
#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>
#endif

// dlib's arithmetic has no fused multiply-adds (the dlib-bin wheel is built without them): keep the
// compiler from contracting a * b + c here too, whatever -march the build uses.
#if defined(__clang__)
#pragma clang fp contract(off)
#elif defined(__GNUC__)
#pragma GCC optimize("fp-contract=off")
#endif

namespace {

constexpr size_t kLeafAlign = 64;  // a cache line
constexpr size_t kHugePage = size_t(2) << 20;
#ifndef GAZESEL_SHAPE_PREFETCH
#define GAZESEL_SHAPE_PREFETCH 10
#endif
constexpr size_t kPrefetchAhead = GAZESEL_SHAPE_PREFETCH;  // trees whose leaves are in flight while one is added
constexpr uint64_t kMaxFeatures = 65535;  // split indices are stored as uint16

// ------------------------------------------------------------------------------------------
// Reading dlib's serialization

struct FormatError {
    std::string what;
    size_t offset;
};

class Reader {
public:
    Reader(const unsigned char* data, size_t size) : p_(data), begin_(data), end_(data + size) {}

    size_t offset() const { return static_cast<size_t>(p_ - begin_); }
    size_t remaining() const { return static_cast<size_t>(end_ - p_); }

    [[noreturn]] void fail(const std::string& what) const { throw FormatError{what, offset()}; }

    // A dlib integer: returns its magnitude and sign; `max_bytes` is the size of the C++ type.
    void integer(const char* name, unsigned max_bytes, uint64_t* magnitude, bool* negative) {
        if (p_ >= end_) fail(std::string("the file ends where ") + name + " should be");
        const unsigned char control = *p_;
        const unsigned size = control & 0x0F;
        if ((control & 0x70) != 0 || size == 0 || size > max_bytes)
            fail(std::string("bad integer control byte 0x") + hex(control) + " for " + name);
        if (remaining() < 1 + static_cast<size_t>(size)) fail(std::string("the file ends inside ") + name);
        uint64_t v = 0;
        for (unsigned i = size; i > 0; --i) v = (v << 8) | p_[i];
        p_ += 1 + size;
        *magnitude = v;
        *negative = (control & 0x80) != 0;
    }

    uint64_t unsigned_long(const char* name) {
        uint64_t v;
        bool neg;
        integer(name, 8, &v, &neg);
        if (neg) fail(std::string("negative value for the unsigned ") + name);
        return v;
    }

    int64_t signed_int(const char* name, unsigned bytes, int64_t lo, int64_t hi) {
        uint64_t v;
        bool neg;
        integer(name, bytes, &v, &neg);
        if (v > static_cast<uint64_t>(INT64_MAX)) fail(std::string("value out of range for ") + name);
        const int64_t s = neg ? -static_cast<int64_t>(v) : static_cast<int64_t>(v);
        if (s < lo || s > hi) fail(std::string("value out of range for ") + name);
        return s;
    }

    // A float as dlib reads one: ldexp((float)mantissa, exponent). Non-finite values are refused
    // (no trained model has them; they would make every prediction NaN).
    float real(const char* name) {
        if (p_ < end_ && (*p_ & 0x70) != 0) fail(std::string("old text float format for ") + name + " (not supported)");
        const int64_t mantissa = signed_int(name, 8, INT64_MIN + 1, INT64_MAX);
        const int64_t exponent = signed_int(name, 2, INT16_MIN, INT16_MAX);
        if (exponent >= 32000) fail(std::string("non-finite value (inf or NaN) for ") + name);
        const float v = std::ldexp(static_cast<float>(mantissa), static_cast<int>(exponent));
        if (!std::isfinite(v)) fail(std::string("value overflows a float for ") + name);
        return v;
    }

    // A vector's size, at most what the remaining bytes can hold at `min_bytes` per element.
    size_t size(const char* name, size_t min_bytes) {
        const uint64_t n = unsigned_long(name);
        if (n > remaining() / min_bytes) fail(std::string("size ") + std::to_string(n) + " of " + name +
                                              " exceeds what the rest of the file can hold");
        return static_cast<size_t>(n);
    }

    // The dimensions of a matrix<float,0,1>: its number of rows (its entries follow).
    size_t column_rows(const char* name) {
        const int64_t nr = signed_int(name, 8, -(INT64_C(1) << 40), INT64_C(1) << 40);
        const int64_t nc = signed_int(name, 8, -(INT64_C(1) << 40), INT64_C(1) << 40);
        const int64_t r = nr < 0 ? -nr : nr, c = nc < 0 ? -nc : nc;
        if (c != 1 && !(r == 0 && c == 0)) fail(std::string("expected a column vector for ") + name +
                                                ", got " + std::to_string(r) + " x " + std::to_string(c));
        if (static_cast<uint64_t>(r) > remaining() / 4) fail(std::string("size of ") + name +
                                                            " exceeds what the rest of the file can hold");
        return static_cast<size_t>(r);
    }

    // A matrix<float,0,1>: returns its number of rows, its entries appended to `out`.
    size_t column(const char* name, std::vector<float>* out) {
        const size_t r = column_rows(name);
        for (size_t i = 0; i < r; ++i) out->push_back(real(name));
        return r;
    }

private:
    static std::string hex(unsigned char c) {
        char buf[3];
        std::snprintf(buf, sizeof buf, "%02x", c);
        return buf;
    }
    const unsigned char* p_;
    const unsigned char* begin_;
    const unsigned char* end_;
};

struct Split {
    uint16_t idx1, idx2;
    float thresh;
};

struct Cascade {
    size_t first_tree, num_trees;          // in Model::trees
    std::vector<uint16_t> anchor;          // the feature pixels' anchor landmarks
    std::vector<float> delta;              // their offsets (x, y) from the anchor, normalised
};

struct Tree {
    size_t first_split, num_splits;  // in Model::splits
    size_t first_leaf;               // in Model::leaves, a multiple of Model::stride
};

struct AlignedFloats {
    float* data = nullptr;
    ~AlignedFloats() { std::free(data); }
};

struct Model {
    size_t parts = 0;    // landmarks
    size_t dim = 0;      // 2 * parts: the shape vector's length
    size_t stride = 0;   // floats between two leaves (dim, rounded up to whole cache lines)
    size_t num_leaves = 0;
    size_t max_features = 0;
    std::vector<float> initial;
    std::vector<Cascade> cascades;
    std::vector<Tree> trees;
    std::vector<Split> splits;
    AlignedFloats leaves;
};

// Parses a whole model file's bytes into `m`; throws FormatError or std::bad_alloc.
void parse_model(const unsigned char* data, size_t size, Model* m) {
    Reader in(data, size);
    const int64_t version = in.signed_int("the version", 4, INT32_MIN, INT32_MAX);
    if (version != 1) in.fail("unsupported version " + std::to_string(version) + " (expected 1)");

    in.column("initial_shape", &m->initial);
    if (m->initial.empty() || m->initial.size() % 2 != 0)
        in.fail("initial_shape has " + std::to_string(m->initial.size()) + " entries (expected an even number > 0)");
    m->dim = m->initial.size();
    m->parts = m->dim / 2;
    m->stride = (m->dim + kLeafAlign / sizeof(float) - 1) / (kLeafAlign / sizeof(float)) * (kLeafAlign / sizeof(float));
    {  // the initial shape must have a spread, or the similarity transform is undefined
        double mx = 0, my = 0;
        for (size_t k = 0; k < m->parts; ++k) mx += m->initial[2 * k], my += m->initial[2 * k + 1];
        mx /= static_cast<double>(m->parts), my /= static_cast<double>(m->parts);
        double s = 0;
        for (size_t k = 0; k < m->parts; ++k) {
            const double dx = m->initial[2 * k] - mx, dy = m->initial[2 * k + 1] - my;
            s += dx * dx + dy * dy;
        }
        if (!(s > 0)) in.fail("initial_shape has all its points at one place");
    }

    // The leaves go straight into their buffer, sized by how many leaves the file could hold at
    // most (a serialized leaf takes at least 4 bytes per entry and 4 for its dimensions); only the
    // pages written take memory. They are in 2 MB pages where the kernel offers them (Linux
    // transparent huge pages): the prediction reads one leaf in each of thousands of places, and
    // with 4 kB pages nearly every read would also miss the TLB.
    const size_t max_leaves = size / (4 * m->dim + 4);
    const size_t bytes = std::max((max_leaves * m->stride * sizeof(float) + kHugePage - 1) / kHugePage, size_t(1)) * kHugePage;
    m->leaves.data = static_cast<float*>(std::aligned_alloc(kHugePage, bytes));
    if (!m->leaves.data) throw std::bad_alloc();
#ifdef MADV_HUGEPAGE
    madvise(m->leaves.data, bytes, MADV_HUGEPAGE);  // advice only: failure changes nothing
#endif
    const size_t num_cascades = in.size("forests", 1);
    m->cascades.resize(num_cascades);
    for (size_t c = 0; c < num_cascades; ++c) {
        const size_t num_trees = in.size("a forest", 2);
        m->cascades[c].first_tree = m->trees.size();
        m->cascades[c].num_trees = num_trees;
        for (size_t t = 0; t < num_trees; ++t) {
            Tree tree;
            tree.num_splits = in.size("a tree's splits", 8);
            tree.first_split = m->splits.size();
            for (size_t s = 0; s < tree.num_splits; ++s) {
                const uint64_t i1 = in.unsigned_long("a split's idx1");
                const uint64_t i2 = in.unsigned_long("a split's idx2");
                const float thresh = in.real("a split's thresh");
                if (i1 >= kMaxFeatures || i2 >= kMaxFeatures)
                    in.fail("split feature index " + std::to_string(i1 >= kMaxFeatures ? i1 : i2) +
                            " beyond any feature (at most " + std::to_string(kMaxFeatures) + " are supported)");
                m->splits.push_back(Split{static_cast<uint16_t>(i1), static_cast<uint16_t>(i2), thresh});
            }
            const size_t num_leaf = in.size("a tree's leaf_values", 4);
            if (num_leaf != tree.num_splits + 1)
                in.fail("a tree with " + std::to_string(tree.num_splits) + " splits has " + std::to_string(num_leaf) +
                        " leaves (expected " + std::to_string(tree.num_splits + 1) + ")");
            tree.first_leaf = m->num_leaves * m->stride;
            for (size_t l = 0; l < num_leaf; ++l) {
                const size_t rows = in.column_rows("a leaf value");
                if (rows != m->dim)
                    in.fail("a leaf value has " + std::to_string(rows) + " entries (expected " + std::to_string(m->dim) + ")");
                if (m->num_leaves >= max_leaves) in.fail("more leaves than the file can hold");  // (cannot happen)
                float* dst = m->leaves.data + m->num_leaves * m->stride;
                for (size_t k = 0; k < m->dim; ++k) dst[k] = in.real("a leaf value");
                std::fill(dst + m->dim, dst + m->stride, 0.0f);
                ++m->num_leaves;
            }
            m->trees.push_back(tree);
        }
    }

    const size_t num_anchor = in.size("anchor_idx", 1);
    if (num_anchor != num_cascades)
        in.fail("anchor_idx has " + std::to_string(num_anchor) + " cascades, forests " + std::to_string(num_cascades));
    for (size_t c = 0; c < num_cascades; ++c) {
        const size_t n = in.size("an anchor_idx cascade", 2);
        if (n > kMaxFeatures) in.fail("a cascade with " + std::to_string(n) + " features (at most " +
                                      std::to_string(kMaxFeatures) + " are supported)");
        m->cascades[c].anchor.resize(n);
        for (size_t k = 0; k < n; ++k) {
            const uint64_t a = in.unsigned_long("an anchor index");
            if (a >= m->parts) in.fail("anchor index " + std::to_string(a) + " beyond the " +
                                       std::to_string(m->parts) + " landmarks");
            m->cascades[c].anchor[k] = static_cast<uint16_t>(a);
        }
        if (n > m->max_features) m->max_features = n;
    }

    const size_t num_deltas = in.size("deltas", 1);
    if (num_deltas != num_cascades)
        in.fail("deltas has " + std::to_string(num_deltas) + " cascades, forests " + std::to_string(num_cascades));
    for (size_t c = 0; c < num_cascades; ++c) {
        const size_t n = in.size("a deltas cascade", 8);
        if (n != m->cascades[c].anchor.size())
            in.fail("cascade " + std::to_string(c) + " has " + std::to_string(n) + " deltas and " +
                    std::to_string(m->cascades[c].anchor.size()) + " anchors");
        m->cascades[c].delta.resize(2 * n);
        for (size_t k = 0; k < 2 * n; ++k) m->cascades[c].delta[k] = in.real("a delta");
    }
    if (in.remaining() != 0) in.fail(std::to_string(in.remaining()) + " bytes after the model");

    for (size_t c = 0; c < num_cascades; ++c) {  // every split's features exist in its cascade
        const Cascade& cas = m->cascades[c];
        for (size_t t = cas.first_tree; t < cas.first_tree + cas.num_trees; ++t) {
            const Tree& tree = m->trees[t];
            for (size_t s = tree.first_split; s < tree.first_split + tree.num_splits; ++s) {
                const Split& sp = m->splits[s];
                if (sp.idx1 >= cas.anchor.size() || sp.idx2 >= cas.anchor.size())
                    throw FormatError{"split feature index " + std::to_string(std::max(sp.idx1, sp.idx2)) +
                                          " in cascade " + std::to_string(c) + " beyond its " +
                                          std::to_string(cas.anchor.size()) + " features",
                                      in.offset()};
            }
        }
    }
}

// ------------------------------------------------------------------------------------------
// Prediction

struct Image {
    const unsigned char* rgb;  // (h, w, 3), C order
    int64_t h, w;
};

struct Box {
    // the box's corners as dlib's unnormalizing_tform sees them (points converted to float)
    double left, top, width, height;
};

// Maps a normalised shape point into the image and rounds it as dlib does.
inline void to_image(const Box& box, float px, float py, double* x, double* y) {
    *x = std::floor(box.width * static_cast<double>(px) + box.left + 0.5);
    *y = std::floor(box.height * static_cast<double>(py) + box.top + 0.5);
}

// The 2x2 part of the least-squares similarity transform from `from` to `to` (both `parts` points),
// as float: dlib's find_similarity_transform(...).get_m() after matrix_cast<float>.
void similarity(const float* from, const float* to, size_t parts, float* m) {
    const double n = static_cast<double>(parts);
    double mfx = 0, mfy = 0, mtx = 0, mty = 0;
    for (size_t k = 0; k < parts; ++k) {
        mfx += from[2 * k], mfy += from[2 * k + 1];
        mtx += to[2 * k], mty += to[2 * k + 1];
    }
    mfx /= n, mfy /= n, mtx /= n, mty /= n;
    double sigma = 0, c00 = 0, c01 = 0, c10 = 0, c11 = 0;
    for (size_t k = 0; k < parts; ++k) {
        const double fx = from[2 * k] - mfx, fy = from[2 * k + 1] - mfy;
        const double tx = to[2 * k] - mtx, ty = to[2 * k + 1] - mty;
        sigma += fx * fx + fy * fy;
        c00 += tx * fx, c01 += tx * fy, c10 += ty * fx, c11 += ty * fy;
    }
    // scale * rotation = [[a, -b], [b, a]]: Umeyama's c R in closed form (the conformal part of the
    // covariance over the spread); the 1/n factors of sigma and the covariance cancel
    const double a = (c00 + c11) / sigma, b = (c10 - c01) / sigma;
    m[0] = static_cast<float>(a);
    m[1] = static_cast<float>(-b);
    m[2] = static_cast<float>(b);
    m[3] = static_cast<float>(a);
}

// dlib's prediction for one box into `out` (parts x 2 doubles). `feat` and `leaf` are scratch
// space of at least max_features floats and the largest cascade's tree count.
void predict_one(const Model& m, const Image& img, const Box& box, float* shape, float* feat, size_t* leaf,
                 double* out) {
    std::memcpy(shape, m.initial.data(), m.dim * sizeof(float));
    const size_t stride = m.stride;
    for (const Cascade& cas : m.cascades) {
        float t[4];
        similarity(m.initial.data(), shape, m.parts, t);
        const size_t nf = cas.anchor.size();
        for (size_t k = 0; k < nf; ++k) {
            const float dx = cas.delta[2 * k], dy = cas.delta[2 * k + 1];
            const size_t a = cas.anchor[k];
            const float px = (t[0] * dx + t[1] * dy) + shape[2 * a];
            const float py = (t[2] * dx + t[3] * dy) + shape[2 * a + 1];
            double x, y;
            to_image(box, px, py, &x, &y);
            if (x >= 0 && y >= 0 && x < static_cast<double>(img.w) && y < static_cast<double>(img.h)) {
                const unsigned char* p = img.rgb + (static_cast<int64_t>(y) * img.w + static_cast<int64_t>(x)) * 3;
                feat[k] = static_cast<float>((static_cast<unsigned>(p[0]) + p[1] + p[2]) / 3);
            } else {
                feat[k] = 0.0f;
            }
        }
        // all the tree walks first (the splits are small and mostly cached) ...
        const Tree* trees = m.trees.data() + cas.first_tree;
        const size_t nt = cas.num_trees;
        for (size_t i = 0; i < nt; ++i) {
            const Split* sp = m.splits.data() + trees[i].first_split;
            const size_t ns = trees[i].num_splits;
            size_t node = 0;
            while (node < ns) node = (feat[sp[node].idx1] - feat[sp[node].idx2] > sp[node].thresh) ? 2 * node + 1 : 2 * node + 2;
            leaf[i] = trees[i].first_leaf + (node - ns) * stride;
        }
        // ... then the leaves, in tree order, each prefetched kPrefetchAhead trees before it is added
        const float* leaves = m.leaves.data;
        const size_t lines = stride * sizeof(float) / kLeafAlign;
        for (size_t i = 0; i < nt && i < kPrefetchAhead; ++i)
            for (size_t l = 0; l < lines; ++l) __builtin_prefetch(leaves + leaf[i] + l * (kLeafAlign / sizeof(float)));
        for (size_t i = 0; i < nt; ++i) {
            if (i + kPrefetchAhead < nt) {
                const float* next = leaves + leaf[i + kPrefetchAhead];
                for (size_t l = 0; l < lines; ++l) __builtin_prefetch(next + l * (kLeafAlign / sizeof(float)));
            }
            const float* v = leaves + leaf[i];
            for (size_t d = 0; d < m.dim; ++d) shape[d] += v[d];
        }
    }
    for (size_t k = 0; k < m.parts; ++k) to_image(box, shape[2 * k], shape[2 * k + 1], &out[2 * k], &out[2 * k + 1]);
}

// ------------------------------------------------------------------------------------------
// The Python type

struct PredictorObject {
    PyObject_HEAD
    Model* model;
};

void predictor_dealloc(PyObject* self) {
    PyTypeObject* type = Py_TYPE(self);
    delete reinterpret_cast<PredictorObject*>(self)->model;
    type->tp_free(self);
    Py_DECREF(type);  // a heap type: its instances hold a reference to it
}

// A model file's bytes: mapped read-only where POSIX allows (the page cache, no copy), else read.
class FileBytes {
public:
    ~FileBytes() {
#if defined(__unix__) || defined(__APPLE__)
        if (map_) munmap(map_, size_);
#endif
    }

    bool open(const char* path, std::string* error) {
#if defined(__unix__) || defined(__APPLE__)
        const int fd = ::open(path, O_RDONLY | O_CLOEXEC);
        if (fd < 0) {
            *error = std::strerror(errno);
            return false;
        }
        struct stat st;
        bool ok = fstat(fd, &st) == 0;
        if (ok && !S_ISREG(st.st_mode)) {
            *error = "not a regular file";
            ok = false;
        } else if (!ok) {
            *error = std::strerror(errno);
        } else if (st.st_size > 0) {
            size_ = static_cast<size_t>(st.st_size);
            void* p = mmap(nullptr, size_, PROT_READ, MAP_PRIVATE, fd, 0);
            if (p == MAP_FAILED) {
                *error = std::strerror(errno);
                size_ = 0;
                ok = false;
            } else {
                map_ = p;
                madvise(map_, size_, MADV_SEQUENTIAL);
            }
        }
        ::close(fd);
        return ok;
#else
        FILE* f = std::fopen(path, "rb");
        if (!f) {
            *error = std::strerror(errno);
            return false;
        }
        unsigned char chunk[1 << 16];
        size_t got;
        while ((got = std::fread(chunk, 1, sizeof chunk, f)) > 0) buf_.insert(buf_.end(), chunk, chunk + got);
        const bool ok = !std::ferror(f);
        if (!ok) *error = "could not read the file";
        std::fclose(f);
        size_ = buf_.size();
        return ok;
#endif
    }

    const unsigned char* data() const { return map_ ? static_cast<const unsigned char*>(map_) : buf_.data(); }
    size_t size() const { return size_; }

private:
    void* map_ = nullptr;
    size_t size_ = 0;
    std::vector<unsigned char> buf_;
};

int predictor_init(PyObject* self, PyObject* args, PyObject* kwds) {
    static const char* kwlist[] = {"path", nullptr};
    PyObject* path_bytes = nullptr;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "O&:ShapePredictor", const_cast<char**>(kwlist),
                                     PyUnicode_FSConverter, &path_bytes))
        return -1;
    const std::string path(PyBytes_AS_STRING(path_bytes));
    Py_DECREF(path_bytes);
    Model* model = nullptr;
    std::string io_error, format_error;
    size_t offset = 0;
    bool no_memory = false;
    Py_BEGIN_ALLOW_THREADS
    try {
        FileBytes bytes;
        if (bytes.open(path.c_str(), &io_error)) {
            model = new Model();
            try {
                parse_model(bytes.data(), bytes.size(), model);
            } catch (const FormatError& e) {
                format_error = e.what;
                offset = e.offset;
                delete model;
                model = nullptr;
            }
        }
    } catch (const std::bad_alloc&) {
        delete model;
        model = nullptr;
        no_memory = true;
    } catch (const std::exception& e) {  // (std::length_error: sizes are bounded by the file's, so not expected)
        delete model;
        model = nullptr;
        format_error = e.what();
    }
    Py_END_ALLOW_THREADS
    if (no_memory) {
        PyErr_NoMemory();
        return -1;
    }
    if (!io_error.empty()) {
        PyErr_Format(PyExc_OSError, "%s: cannot read the model file: %s", path.c_str(), io_error.c_str());
        return -1;
    }
    if (!model) {
        PyErr_Format(PyExc_ValueError, "%s: not a valid dlib shape_predictor file: %s (at byte %zu)", path.c_str(),
                     format_error.c_str(), offset);
        return -1;
    }
    PredictorObject* o = reinterpret_cast<PredictorObject*>(self);
    delete o->model;
    o->model = model;
    return 0;
}

bool check_model(PredictorObject* o) {
    if (o->model) return true;
    PyErr_SetString(PyExc_RuntimeError, "ShapePredictor: no model loaded (__init__ was not called or failed)");
    return false;
}

// predict(image, rects) -> (n, parts, 2) float64
PyObject* predictor_predict(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {
    PredictorObject* o = reinterpret_cast<PredictorObject*>(self);
    if (!check_model(o)) return nullptr;
    if (nargs != 2) {
        PyErr_Format(PyExc_TypeError, "predict: expected 2 arguments (image, rects), got %zd", nargs);
        return nullptr;
    }
    if (!PyArray_Check(args[0])) {
        PyErr_Format(PyExc_TypeError, "image: expected a numpy array (H, W, 3) of uint8 RGB, got %s",
                     Py_TYPE(args[0])->tp_name);
        return nullptr;
    }
    PyArrayObject* im = reinterpret_cast<PyArrayObject*>(args[0]);
    if (PyArray_TYPE(im) != NPY_UBYTE) {
        PyErr_Format(PyExc_TypeError, "image: expected dtype uint8, got %R", reinterpret_cast<PyObject*>(PyArray_DESCR(im)));
        return nullptr;
    }
    if (PyArray_NDIM(im) != 3 || PyArray_DIM(im, 2) != 3) {
        PyObject* shape = PyObject_GetAttrString(args[0], "shape");
        if (shape) {
            PyErr_Format(PyExc_ValueError, "image: expected shape (H, W, 3), got %R", shape);
            Py_DECREF(shape);
        }
        return nullptr;
    }
    if (!PyArray_IS_C_CONTIGUOUS(im)) {
        PyErr_SetString(PyExc_ValueError, "image: expected a C-contiguous array (np.ascontiguousarray), got a strided view");
        return nullptr;
    }
    if (!PyArray_Check(args[1]) || !PyArray_ISINTEGER(reinterpret_cast<PyArrayObject*>(args[1]))) {
        PyErr_Format(PyExc_TypeError, "rects: expected a numpy integer array (n, 4) of left, top, right, bottom, got %s",
                     PyArray_Check(args[1]) ? "a non-integer array" : Py_TYPE(args[1])->tp_name);
        return nullptr;
    }
    PyArrayObject* r = reinterpret_cast<PyArrayObject*>(
        PyArray_FromAny(args[1], PyArray_DescrFromType(NPY_INT64), 0, 0, NPY_ARRAY_CARRAY_RO, nullptr));
    if (!r) return nullptr;
    if (PyArray_NDIM(r) != 2 || PyArray_DIM(r, 1) != 4) {
        PyObject* shape = PyObject_GetAttrString(args[1], "shape");
        if (shape) {
            PyErr_Format(PyExc_ValueError, "rects: expected shape (n, 4), got %R", shape);
            Py_DECREF(shape);
        }
        Py_DECREF(r);
        return nullptr;
    }
    const npy_intp n = PyArray_DIM(r, 0);
    const int64_t* rv = static_cast<const int64_t*>(PyArray_DATA(r));
    for (npy_intp i = 0; i < n; ++i) {
        const int64_t* b = rv + 4 * i;
        constexpr int64_t lim = INT64_C(1) << 31;
        if (std::any_of(b, b + 4, [](int64_t v) { return v <= -lim || v >= lim; })) {
            PyErr_Format(PyExc_ValueError, "rects: row %zd has a coordinate beyond +-2^31 pixels", static_cast<Py_ssize_t>(i));
            Py_DECREF(r);
            return nullptr;
        }
        if (b[2] < b[0] || b[3] < b[1]) {
            PyErr_Format(PyExc_ValueError, "rects: row %zd = (%lld, %lld, %lld, %lld): expected left <= right and top <= bottom",
                         static_cast<Py_ssize_t>(i), static_cast<long long>(b[0]), static_cast<long long>(b[1]),
                         static_cast<long long>(b[2]), static_cast<long long>(b[3]));
            Py_DECREF(r);
            return nullptr;
        }
    }
    const Model& m = *o->model;
    npy_intp dims[3] = {n, static_cast<npy_intp>(m.parts), 2};
    PyObject* out = PyArray_SimpleNew(3, dims, NPY_DOUBLE);
    if (!out) {
        Py_DECREF(r);
        return nullptr;
    }
    double* po = static_cast<double*>(PyArray_DATA(reinterpret_cast<PyArrayObject*>(out)));
    const Image img{static_cast<const unsigned char*>(PyArray_DATA(im)), PyArray_DIM(im, 0), PyArray_DIM(im, 1)};
    size_t max_trees = 0;
    for (const Cascade& c : m.cascades) max_trees = c.num_trees > max_trees ? c.num_trees : max_trees;
    bool no_memory = false;
    // The image array stays alive (the caller holds it) and numpy arrays never move their data, but
    // another thread could write into it meanwhile: then the features read are what was there.
    Py_BEGIN_ALLOW_THREADS
    try {
        std::vector<float> shape(m.dim), feat(m.max_features);
        std::vector<size_t> leaf(max_trees);
        for (npy_intp i = 0; i < n; ++i) {
            const int64_t* b = rv + 4 * i;
            // dlib builds the box's transform from its corners converted to float points
            const double left = static_cast<float>(b[0]), top = static_cast<float>(b[1]);
            const double right = static_cast<float>(b[2]), bottom = static_cast<float>(b[3]);
            const Box box{left, top, right - left, bottom - top};
            predict_one(m, img, box, shape.data(), feat.data(), leaf.data(), po + i * 2 * m.parts);
        }
    } catch (const std::bad_alloc&) {
        no_memory = true;
    }
    Py_END_ALLOW_THREADS
    Py_DECREF(r);
    if (no_memory) {
        Py_DECREF(out);
        return PyErr_NoMemory();
    }
    return out;
}

PyObject* predictor_get(PyObject* self, void* which) {
    PredictorObject* o = reinterpret_cast<PredictorObject*>(self);
    if (!check_model(o)) return nullptr;
    const Model& m = *o->model;
    switch (reinterpret_cast<intptr_t>(which)) {
        case 0: return PyLong_FromSize_t(m.parts);
        case 1: return PyLong_FromSize_t(m.cascades.size());
        case 2: return PyLong_FromSize_t(m.trees.size());
        default: return PyLong_FromSize_t(m.num_leaves);
    }
}

PyMethodDef predictor_methods[] = {
    {"predict", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)(void)>(predictor_predict)), METH_FASTCALL,
     "predict(image, rects) -> ndarray (n, num_parts, 2) float64\n\n"
     "dlib's landmarks (whole pixels x, y) of each box in a C-contiguous (H, W, 3) uint8 RGB image;\n"
     "rects: (n, 4) integers left, top, right, bottom (inclusive, dlib's rectangle). Runs without the GIL."},
    {nullptr, nullptr, 0, nullptr}};

PyGetSetDef predictor_getset[] = {
    {"num_parts", predictor_get, nullptr, "Landmarks per face.", reinterpret_cast<void*>(0)},
    {"num_cascades", predictor_get, nullptr, "Cascades of the model.", reinterpret_cast<void*>(1)},
    {"num_trees", predictor_get, nullptr, "Regression trees over all cascades.", reinterpret_cast<void*>(2)},
    {"num_leaves", predictor_get, nullptr, "Leaves over all trees.", reinterpret_cast<void*>(3)},
    {nullptr, nullptr, nullptr, nullptr, nullptr}};

PyType_Slot predictor_slots[] = {
    {Py_tp_doc, const_cast<char*>(
        "ShapePredictor(path)\n\n"
        "dlib's shape_predictor model file (dlib's serialization), loaded for predict(); a ValueError\n"
        "naming the file and the fault for anything that is not a well-formed model.")},
    {Py_tp_new, reinterpret_cast<void*>(PyType_GenericNew)},
    {Py_tp_init, reinterpret_cast<void*>(predictor_init)},
    {Py_tp_dealloc, reinterpret_cast<void*>(predictor_dealloc)},
    {Py_tp_methods, predictor_methods},
    {Py_tp_getset, predictor_getset},
    {0, nullptr}};

PyType_Spec predictor_spec = {"gazesel.vision._shape.ShapePredictor", sizeof(PredictorObject), 0, Py_TPFLAGS_DEFAULT,
                              predictor_slots};

PyModuleDef moduledef = {PyModuleDef_HEAD_INIT, "_shape",
                         "dlib's shape predictor on dlib's model file, compiled (see gazesel/vision/_shape.cpp).", -1,
                         nullptr, nullptr, nullptr, nullptr, nullptr};

}  // namespace

PyMODINIT_FUNC PyInit__shape(void) {
    import_array();
    PyObject* mod = PyModule_Create(&moduledef);
    if (!mod) return nullptr;
    PyObject* type = PyType_FromSpec(&predictor_spec);
    if (!type || PyModule_AddObject(mod, "ShapePredictor", type) < 0) {
        Py_XDECREF(type);
        Py_DECREF(mod);
        return nullptr;
    }
    return mod;
}
