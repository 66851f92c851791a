// gazesel.assign._native: the compiled linear-assignment solver.
//
// A dense shortest-augmenting-path solver of the Jonker-Volgenant family (column
// reduction, reduction transfer, a pass of augmenting row reduction, then a
// Dijkstra-like augmentation per free row), rectangular, with scipy's semantics:
//   * +inf (or -inf when maximising) marks a forbidden pair; NaN, and -inf when
//     minimising (+inf when maximising), are invalid;
//   * a problem whose min(n, m) rows cannot all be matched is infeasible;
//   * the caller's array is never written; float32 / integer / bool input is converted
//     to float64 by numpy's safe casting exactly as scipy does;
//   * the GIL is released while large problems are solved.
// All arithmetic is float64, in the same order whichever kernels run: the row scans of the
// augmenting row reduction and of the augmentation exist as portable scalar code and as
// AVX2 and AVX-512 code chosen at run time on CPUs that have it (the build itself needs no
// -march); all pick the same columns (the first index among equal values), so they return
// the same assignment.
// A sparse max-weight matching (rows may stay unmatched) and the connected components of a
// bipartite graph serve gazesel.assign.select (no scipy on the compiled path). The selection
// server's arithmetic is in gazesel/fleet/_arith.cpp.
//
// Written for gazesel from the published algorithms (Jonker & Volgenant 1987; Crouse 2016).

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

#include <algorithm>
#include <climits>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <new>
#include <vector>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

// AVX2 and AVX-512 (F + VL) kernels are compiled with function-level target attributes
// (GCC, Clang on x86-64) and used only when the CPU reports them; everything else is
// baseline code.
#if (defined(__GNUC__) || defined(__clang__)) && defined(__x86_64__)
#define GZ_HAVE_AVX2 1
#include <immintrin.h>
#define GZ_AVX2 __attribute__((target("avx2")))
#define GZ_AVX512 __attribute__((target("avx512f,avx512vl")))
#else
#define GZ_HAVE_AVX2 0
#endif

namespace {

constexpr double INF = std::numeric_limits<double>::infinity();

enum Status : int { LSAP_OK = 0, LSAP_INVALID = 1, LSAP_INFEASIBLE = 2, LSAP_NOMEM = 3 };

// Passes of augmenting row reduction (Jonker-Volgenant's ARR; see augmenting_row_reduction).
constexpr int ARR_PASSES = 1;

// Problems with this many entries or more are solved without the GIL.
constexpr npy_intp GIL_RELEASE_ENTRIES = 4096;

// The kernels in use: the widest the CPU has (set at import).
enum Simd : int { SIMD_NONE = 0, SIMD_AVX2 = 1, SIMD_AVX512 = 2 };
int g_simd = SIMD_NONE;

// Below this many columns the scalar kernels are faster (no call and lane set-up per row),
// and below AVX512_MIN_COLUMNS the AVX2 ones are (measured on an AMD EPYC, Zen 5).
constexpr int SIMD_MIN_COLUMNS = 32;
constexpr int AVX512_MIN_COLUMNS = 128;

int detect_simd() {
#if GZ_HAVE_AVX2
    __builtin_cpu_init();
    if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512vl")) return SIMD_AVX512;
    if (__builtin_cpu_supports("avx2")) return SIMD_AVX2;
#endif
    return SIMD_NONE;
}

// ---------------------------------------------------------------------------------
// Workspace: one block, on the stack for small problems, on the heap otherwise.

struct Work {
    double* v = nullptr;     // column duals, m
    double* d = nullptr;     // shortest-path labels, m (NaN: column already scanned)
    double* fpen = nullptr;  // 0 for a free column, +inf for an assigned one, m
    double* dready = nullptr;// label of each scanned column, in scan order, m
    int* x = nullptr;        // column of each row, n (-1 = free)
    int* y = nullptr;        // row of each column, m (-1 = free)
    int* pred = nullptr;     // predecessor row of each column on the path, m
    int* col = nullptr;      // scanned columns in scan order, m
    int* freerows = nullptr; // free rows, n
    int* aux = nullptr;      // matches per row (n) and column argmins (m), n + m
    void* heap = nullptr;

    static size_t bytes(int n, int m) {
        return sizeof(double) * 4 * (size_t)m + sizeof(int) * (4 * (size_t)m + 3 * (size_t)n + (size_t)m);
    }
    void carve(void* block, int n, int m) {
        char* p = static_cast<char*>(block);
        v = reinterpret_cast<double*>(p); p += sizeof(double) * (size_t)m;
        d = reinterpret_cast<double*>(p); p += sizeof(double) * (size_t)m;
        fpen = reinterpret_cast<double*>(p); p += sizeof(double) * (size_t)m;
        dready = reinterpret_cast<double*>(p); p += sizeof(double) * (size_t)m;
        x = reinterpret_cast<int*>(p); p += sizeof(int) * (size_t)n;
        y = reinterpret_cast<int*>(p); p += sizeof(int) * (size_t)m;
        pred = reinterpret_cast<int*>(p); p += sizeof(int) * (size_t)m;
        col = reinterpret_cast<int*>(p); p += sizeof(int) * (size_t)m;
        freerows = reinterpret_cast<int*>(p); p += sizeof(int) * (size_t)n;
        aux = reinterpret_cast<int*>(p);
    }
};

constexpr size_t STACK_WORK_BYTES = 12288;

template <bool NEG>
inline double load(const double* p) {
    return NEG ? -*p : *p;
}

// Column minima v[j] = min_i c[i][j] with the first row reaching it (imin), in one
// row-major sweep; false if an entry is NaN or -inf (after the sign). `scratch` holds n
// doubles. SSE2 (every x86-64) processes two columns per step.
template <bool NEG>
bool column_minima(int n, const double* c, double* v, int* imin, double* scratch) {
    for (int j = 0; j < n; ++j) {
        v[j] = INF;
        imin[j] = 0;
    }
#if defined(__SSE2__)
    double* idx = scratch;  // row index of the minimum, as a double (exact below 2**53)
    for (int j = 0; j < n; ++j) idx[j] = 0.0;
    const __m128d ninf = _mm_set1_pd(-INF);
    const __m128d sign = _mm_set1_pd(-0.0);
    __m128d okv = _mm_castsi128_pd(_mm_set1_epi32(-1));
    int okscalar = 1;
    const int n2 = n & ~1;
    for (int i = 0; i < n; ++i) {
        const double* row = c + (size_t)i * (size_t)n;
        const __m128d iv = _mm_set1_pd((double)i);
        int j = 0;
        for (; j < n2; j += 2) {
            __m128d z = _mm_loadu_pd(row + j);
            if (NEG) z = _mm_xor_pd(z, sign);
            okv = _mm_and_pd(okv, _mm_cmpgt_pd(z, ninf));
            const __m128d vj = _mm_loadu_pd(v + j);
            const __m128d lt = _mm_cmplt_pd(z, vj);
            _mm_storeu_pd(v + j, _mm_or_pd(_mm_and_pd(lt, z), _mm_andnot_pd(lt, vj)));
            const __m128d ij = _mm_loadu_pd(idx + j);
            _mm_storeu_pd(idx + j, _mm_or_pd(_mm_and_pd(lt, iv), _mm_andnot_pd(lt, ij)));
        }
        for (; j < n; ++j) {
            const double z = load<NEG>(row + j);
            okscalar &= (z > -INF);
            if (z < v[j]) {
                v[j] = z;
                idx[j] = (double)i;
            }
        }
    }
    for (int j = 0; j < n; ++j) imin[j] = (int)idx[j];
    return okscalar && _mm_movemask_pd(okv) == 3;
#else
    (void)scratch;
    int ok = 1;
    for (int i = 0; i < n; ++i) {
        const double* row = c + (size_t)i * (size_t)n;
        for (int j = 0; j < n; ++j) {
            const double z = load<NEG>(row + j);
            ok &= (z > -INF);  // false for NaN and -inf
            if (z < v[j]) {
                v[j] = z;
                imin[j] = i;
            }
        }
    }
    return ok != 0;
#endif
}

// min over j in [a, b) of row[j] - v[j], with four independent accumulators.
template <bool NEG>
inline double reduced_min(const double* row, const double* v, int a, int b) {
    double m0 = INF, m1 = INF, m2 = INF, m3 = INF;
    int j = a;
#if defined(__SSE2__)
    {
        __m128d s0 = _mm_set1_pd(INF), s1 = _mm_set1_pd(INF);
        const __m128d sign = _mm_set1_pd(-0.0);
        for (; j + 4 <= b; j += 4) {
            __m128d z0 = _mm_loadu_pd(row + j), z1 = _mm_loadu_pd(row + j + 2);
            if (NEG) {
                z0 = _mm_xor_pd(z0, sign);
                z1 = _mm_xor_pd(z1, sign);
            }
            s0 = _mm_min_pd(s0, _mm_sub_pd(z0, _mm_loadu_pd(v + j)));
            s1 = _mm_min_pd(s1, _mm_sub_pd(z1, _mm_loadu_pd(v + j + 2)));
        }
        double t[4];
        _mm_storeu_pd(t, s0);
        _mm_storeu_pd(t + 2, s1);
        m0 = t[0]; m1 = t[1]; m2 = t[2]; m3 = t[3];
    }
#endif
    for (; j + 4 <= b; j += 4) {
        const double h0 = load<NEG>(row + j) - v[j];
        const double h1 = load<NEG>(row + j + 1) - v[j + 1];
        const double h2 = load<NEG>(row + j + 2) - v[j + 2];
        const double h3 = load<NEG>(row + j + 3) - v[j + 3];
        m0 = h0 < m0 ? h0 : m0;
        m1 = h1 < m1 ? h1 : m1;
        m2 = h2 < m2 ? h2 : m2;
        m3 = h3 < m3 ? h3 : m3;
    }
    for (; j < b; ++j) {
        const double h = load<NEG>(row + j) - v[j];
        m0 = h < m0 ? h : m0;
    }
    return std::min(std::min(m0, m1), std::min(m2, m3));
}

// ---------------------------------------------------------------------------------
// Row kernels. Every kernel set (scalar, AVX2, AVX-512) computes the same values with the same
// float64 operations and breaks ties the same way (the first column index wins).

// The two smallest reduced costs row[j] - v[j] of a row, as in JV's augmenting row
// reduction: u1 at the first column j1 reaching it, u2 the second smallest (u2 == u1 on a
// tie) at the first column j2 != j1 reaching it; j1 = -1 when every entry is +inf.
struct Umins {
    double u1, u2;
    int j1, j2;
};

// Insert (h, j) into the two smallest so far; a candidate with a smaller index wins a tie
// (candidates may come in any order).
inline void umins_insert(Umins& r, double h, int j) {
    if (h < r.u1 || (h == r.u1 && j < r.j1 && h < INF)) {
        r.u2 = r.u1;
        r.j2 = r.j1;
        r.u1 = h;
        r.j1 = j;
    } else if (j != r.j1 && (h < r.u2 || (h == r.u2 && (r.j2 < 0 || j < r.j2) && h < INF))) {
        r.u2 = h;
        r.j2 = j;
    }
}

// One pass of the augmentation's Dijkstra search over row i (h = its reduced cost at the
// current distance `lvl`): for every column not yet reached (d[j] not NaN),
// d[j] = min(d[j], row[j] - v[j] - h) and pred[j] = i where it decreased. A column lowered
// to exactly `lvl` is at the current distance: a free one ends the search (jend, the
// first such column); an assigned one joins the columns to scan at this distance (its d
// becomes NaN, it is appended to `ready` with label lvl), in index order. Returns the
// smallest d over the columns not reached, with its first column, and the smallest over
// the free ones (d + fpen). INIT: d[j] = row[j] - v[j], pred[j] = i, no other effect.
struct PassMin {
    double mn, mnfree;
    int jmin;
    int jend;
};

struct Ready {
    int* col;     // reached columns in order
    double* lab;  // their labels
    int n;
};

struct ScalarKernels {
    template <bool NEG>
    static Umins umins(const double* row, const double* v, int m) {
        Umins r{INF, INF, -1, -1};
        for (int j = 0; j < m; ++j) {
            const double h = load<NEG>(row + j) - v[j];
            if (h < r.u2) {
                if (h >= r.u1) {
                    r.u2 = h;
                    r.j2 = j;
                } else {
                    r.u2 = r.u1;
                    r.j2 = r.j1;
                    r.u1 = h;
                    r.j1 = j;
                }
            }
        }
        return r;
    }

    template <bool NEG, bool INIT>
    static PassMin pass(const double* row, const double* v, double* d, int* pred, const double* fpen, int m,
                        int i, double h, double lvl, Ready& rd) {
        const double NaN = std::numeric_limits<double>::quiet_NaN();
        double mn = INF, mf = INF;
        int jm = -1;
        for (int j = 0; j < m; ++j) {
            double dj;
            if (INIT) {
                dj = load<NEG>(row + j) - v[j];
                d[j] = dj;
                pred[j] = i;
            } else {
                dj = d[j];
                const double v2 = load<NEG>(row + j) - v[j] - h;
                if (v2 < dj) {  // false for a column already reached (NaN)
                    pred[j] = i;
                    if (v2 == lvl) {
                        if (fpen[j] == 0.0) return PassMin{lvl, lvl, j, j};
                        rd.col[rd.n] = j;
                        rd.lab[rd.n++] = lvl;
                        dj = NaN;
                    } else {
                        dj = v2;
                    }
                    d[j] = dj;
                }
            }
            if (dj < mn) {
                mn = dj;
                jm = j;
            }
            const double kf = dj + fpen[j];
            if (kf < mf) mf = kf;
        }
        return PassMin{mn, mf, jm, -1};
    }

    // Every column not reached whose label is `target` joins `rd` (in index order).
    static void reach_level(double* d, int m, double target, Ready& rd) {
        const double NaN = std::numeric_limits<double>::quiet_NaN();
        for (int j = 0; j < m; ++j) {
            if (d[j] == target) {
                d[j] = NaN;
                rd.col[rd.n] = j;
                rd.lab[rd.n++] = target;
            }
        }
    }

    // The first free column whose label is `target`.
    static int first_free_at(const double* d, const double* fpen, int m, double target) {
        for (int j = 0; j < m; ++j) {
            if (fpen[j] == 0.0 && d[j] == target) return j;
        }
        return -1;
    }
};

#if GZ_HAVE_AVX2
struct Avx2Kernels {
    template <bool NEG>
    GZ_AVX2 static Umins umins(const double* row, const double* v, int m) {
        const __m256d sign = _mm256_set1_pd(-0.0);
        __m256d u1 = _mm256_set1_pd(INF), u2 = u1;
        __m256d j1 = _mm256_set1_pd(-1.0), j2 = j1;
        __m256d jv = _mm256_setr_pd(0.0, 1.0, 2.0, 3.0);
        const __m256d four = _mm256_set1_pd(4.0);
        int j = 0;
        for (; j + 4 <= m; j += 4) {
            __m256d z = _mm256_loadu_pd(row + j);
            if (NEG) z = _mm256_xor_pd(z, sign);
            const __m256d h = _mm256_sub_pd(z, _mm256_loadu_pd(v + j));
            const __m256d lt1 = _mm256_cmp_pd(h, u1, _CMP_LT_OQ);
            const __m256d lt2 = _mm256_cmp_pd(h, u2, _CMP_LT_OQ);
            u2 = _mm256_blendv_pd(_mm256_blendv_pd(u2, h, lt2), u1, lt1);
            j2 = _mm256_blendv_pd(_mm256_blendv_pd(j2, jv, lt2), j1, lt1);
            u1 = _mm256_blendv_pd(u1, h, lt1);
            j1 = _mm256_blendv_pd(j1, jv, lt1);
            jv = _mm256_add_pd(jv, four);
        }
        alignas(32) double a1[4], a2[4], b1[4], b2[4];
        _mm256_store_pd(a1, u1);
        _mm256_store_pd(a2, u2);
        _mm256_store_pd(b1, j1);
        _mm256_store_pd(b2, j2);
        Umins r{INF, INF, -1, -1};
        for (int k = 0; k < 4; ++k) {
            if (b1[k] >= 0.0) umins_insert(r, a1[k], (int)b1[k]);
            if (b2[k] >= 0.0) umins_insert(r, a2[k], (int)b2[k]);
        }
        for (; j < m; ++j) {
            const double h = load<NEG>(row + j) - v[j];
            if (h < INF) umins_insert(r, h, j);
        }
        return r;
    }

    template <bool NEG, bool INIT>
    GZ_AVX2 static PassMin pass(const double* row, const double* v, double* d, int* pred, const double* fpen,
                                int m, int i, double h, double lvl, Ready& rd) {
        const double NaN = std::numeric_limits<double>::quiet_NaN();
        const __m256d sign = _mm256_set1_pd(-0.0);
        const __m256d vh = _mm256_set1_pd(h);
        const __m256d vl = _mm256_set1_pd(lvl), zero = _mm256_setzero_pd(), vnan = _mm256_set1_pd(NaN);
        const __m128i iv = _mm_set1_epi32(i);
        const __m256i lo = _mm256_setr_epi32(0, 2, 4, 6, 0, 2, 4, 6);
        __m256d vmn = _mm256_set1_pd(INF), vmf = vmn;
        __m256d vjm = _mm256_set1_pd(-1.0);
        __m256d jv = _mm256_setr_pd(0.0, 1.0, 2.0, 3.0);
        const __m256d four = _mm256_set1_pd(4.0);
        int j = 0;
        for (; j + 4 <= m; j += 4) {
            __m256d z = _mm256_loadu_pd(row + j);
            if (NEG) z = _mm256_xor_pd(z, sign);
            __m256d dj;
            if (INIT) {
                dj = _mm256_sub_pd(z, _mm256_loadu_pd(v + j));
                _mm256_storeu_pd(d + j, dj);
                _mm_storeu_si128(reinterpret_cast<__m128i*>(pred + j), iv);
            } else {
                const __m256d v2 = _mm256_sub_pd(_mm256_sub_pd(z, _mm256_loadu_pd(v + j)), vh);
                dj = _mm256_loadu_pd(d + j);
                const __m256d lt = _mm256_cmp_pd(v2, dj, _CMP_LT_OQ);  // false for NaN (reached)
                if (_mm256_movemask_pd(lt)) {
                    const __m128i mk = _mm256_castsi256_si128(_mm256_permutevar8x32_epi32(_mm256_castpd_si256(lt), lo));
                    _mm_maskstore_epi32(pred + j, mk, iv);
                    dj = _mm256_blendv_pd(dj, v2, lt);
                    const __m256d eq = _mm256_and_pd(lt, _mm256_cmp_pd(v2, vl, _CMP_EQ_OQ));
                    int me = _mm256_movemask_pd(eq);
                    if (me) {
                        const __m256d fr = _mm256_and_pd(eq, _mm256_cmp_pd(_mm256_loadu_pd(fpen + j), zero, _CMP_EQ_OQ));
                        const int mf2 = _mm256_movemask_pd(fr);
                        if (mf2) {
                            const int je = j + __builtin_ctz((unsigned)mf2);
                            return PassMin{lvl, lvl, je, je};
                        }
                        dj = _mm256_blendv_pd(dj, vnan, eq);
                        while (me) {
                            rd.col[rd.n] = j + __builtin_ctz((unsigned)me);
                            rd.lab[rd.n++] = lvl;
                            me &= me - 1;
                        }
                    }
                    _mm256_storeu_pd(d + j, dj);
                }
            }
            const __m256d lt2 = _mm256_cmp_pd(dj, vmn, _CMP_LT_OQ);
            vmn = _mm256_blendv_pd(vmn, dj, lt2);
            vjm = _mm256_blendv_pd(vjm, jv, lt2);
            vmf = _mm256_min_pd(_mm256_add_pd(dj, _mm256_loadu_pd(fpen + j)), vmf);  // NaN: keeps vmf
            jv = _mm256_add_pd(jv, four);
        }
        alignas(32) double a[4], b[4], f[4];
        _mm256_store_pd(a, vmn);
        _mm256_store_pd(b, vjm);
        _mm256_store_pd(f, vmf);
        double mn = INF, mf = std::min(std::min(f[0], f[1]), std::min(f[2], f[3]));
        int jm = -1;
        for (int k = 0; k < 4; ++k) {
            if (b[k] >= 0.0 && (a[k] < mn || (a[k] == mn && (int)b[k] < jm))) {
                mn = a[k];
                jm = (int)b[k];
            }
        }
        for (; j < m; ++j) {
            double dj;
            if (INIT) {
                dj = load<NEG>(row + j) - v[j];
                d[j] = dj;
                pred[j] = i;
            } else {
                dj = d[j];
                const double v2 = load<NEG>(row + j) - v[j] - h;
                if (v2 < dj) {
                    pred[j] = i;
                    if (v2 == lvl) {
                        if (fpen[j] == 0.0) return PassMin{lvl, lvl, j, j};
                        rd.col[rd.n] = j;
                        rd.lab[rd.n++] = lvl;
                        dj = NaN;
                    } else {
                        dj = v2;
                    }
                    d[j] = dj;
                }
            }
            if (dj < mn) {
                mn = dj;
                jm = j;
            }
            const double kf = dj + fpen[j];
            if (kf < mf) mf = kf;
        }
        return PassMin{mn, mf, jm, -1};
    }

    GZ_AVX2 static void reach_level(double* d, int m, double target, Ready& rd) {
        const __m256d t = _mm256_set1_pd(target);
        const __m256d vnan = _mm256_set1_pd(std::numeric_limits<double>::quiet_NaN());
        int j = 0;
        for (; j + 4 <= m; j += 4) {
            const __m256d dj = _mm256_loadu_pd(d + j);
            const __m256d eq = _mm256_cmp_pd(dj, t, _CMP_EQ_OQ);
            int mk = _mm256_movemask_pd(eq);
            if (mk) {
                _mm256_storeu_pd(d + j, _mm256_blendv_pd(dj, vnan, eq));
                while (mk) {
                    rd.col[rd.n] = j + __builtin_ctz((unsigned)mk);
                    rd.lab[rd.n++] = target;
                    mk &= mk - 1;
                }
            }
        }
        for (; j < m; ++j) {
            if (d[j] == target) {
                d[j] = std::numeric_limits<double>::quiet_NaN();
                rd.col[rd.n] = j;
                rd.lab[rd.n++] = target;
            }
        }
    }

    GZ_AVX2 static int first_free_at(const double* d, const double* fpen, int m, double target) {
        const __m256d t = _mm256_set1_pd(target), zero = _mm256_setzero_pd();
        int j = 0;
        for (; j + 4 <= m; j += 4) {
            const __m256d hit = _mm256_and_pd(_mm256_cmp_pd(_mm256_loadu_pd(d + j), t, _CMP_EQ_OQ),
                                              _mm256_cmp_pd(_mm256_loadu_pd(fpen + j), zero, _CMP_EQ_OQ));
            const int mk = _mm256_movemask_pd(hit);
            if (mk) return j + __builtin_ctz((unsigned)mk);
        }
        for (; j < m; ++j) {
            if (fpen[j] == 0.0 && d[j] == target) return j;
        }
        return -1;
    }
};

struct Avx512Kernels {
    template <bool NEG>
    GZ_AVX512 static Umins umins(const double* row, const double* v, int m) {
        const __m512d sign = _mm512_set1_pd(-0.0);
        __m512d u1 = _mm512_set1_pd(INF), u2 = u1;
        __m512d j1 = _mm512_set1_pd(-1.0), j2 = j1;
        __m512d jv = _mm512_setr_pd(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0);
        const __m512d eight = _mm512_set1_pd(8.0);
        int j = 0;
        for (; j + 8 <= m; j += 8) {
            __m512d z = _mm512_loadu_pd(row + j);
            if (NEG) z = _mm512_castsi512_pd(_mm512_xor_si512(_mm512_castpd_si512(z), _mm512_castpd_si512(sign)));
            const __m512d h = _mm512_sub_pd(z, _mm512_loadu_pd(v + j));
            const __mmask8 lt1 = _mm512_cmp_pd_mask(h, u1, _CMP_LT_OQ);
            const __mmask8 lt2 = _mm512_cmp_pd_mask(h, u2, _CMP_LT_OQ);
            u2 = _mm512_mask_blend_pd(lt1, _mm512_mask_blend_pd(lt2, u2, h), u1);
            j2 = _mm512_mask_blend_pd(lt1, _mm512_mask_blend_pd(lt2, j2, jv), j1);
            u1 = _mm512_mask_blend_pd(lt1, u1, h);
            j1 = _mm512_mask_blend_pd(lt1, j1, jv);
            jv = _mm512_add_pd(jv, eight);
        }
        alignas(64) double a1[8], a2[8], b1[8], b2[8];
        _mm512_store_pd(a1, u1);
        _mm512_store_pd(a2, u2);
        _mm512_store_pd(b1, j1);
        _mm512_store_pd(b2, j2);
        Umins r{INF, INF, -1, -1};
        for (int k = 0; k < 8; ++k) {
            if (b1[k] >= 0.0) umins_insert(r, a1[k], (int)b1[k]);
            if (b2[k] >= 0.0) umins_insert(r, a2[k], (int)b2[k]);
        }
        for (; j < m; ++j) {
            const double h = load<NEG>(row + j) - v[j];
            if (h < INF) umins_insert(r, h, j);
        }
        return r;
    }

    template <bool NEG, bool INIT>
    GZ_AVX512 static PassMin pass(const double* row, const double* v, double* d, int* pred, const double* fpen,
                                  int m, int i, double h, double lvl, Ready& rd) {
        const double NaN = std::numeric_limits<double>::quiet_NaN();
        const __m512d sign = _mm512_set1_pd(-0.0);
        const __m512d vh = _mm512_set1_pd(h);
        const __m512d vl = _mm512_set1_pd(lvl), zero = _mm512_setzero_pd(), vnan = _mm512_set1_pd(NaN);
        const __m256i iv = _mm256_set1_epi32(i);
        __m512d vmn = _mm512_set1_pd(INF), vmf = vmn;
        __m512d vjm = _mm512_set1_pd(-1.0);
        __m512d jv = _mm512_setr_pd(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0);
        const __m512d eight = _mm512_set1_pd(8.0);
        int j = 0;
        for (; j + 8 <= m; j += 8) {
            __m512d z = _mm512_loadu_pd(row + j);
            if (NEG) z = _mm512_castsi512_pd(_mm512_xor_si512(_mm512_castpd_si512(z), _mm512_castpd_si512(sign)));
            __m512d dj;
            if (INIT) {
                dj = _mm512_sub_pd(z, _mm512_loadu_pd(v + j));
                _mm512_storeu_pd(d + j, dj);
                _mm256_storeu_si256(reinterpret_cast<__m256i*>(pred + j), iv);
            } else {
                const __m512d v2 = _mm512_sub_pd(_mm512_sub_pd(z, _mm512_loadu_pd(v + j)), vh);
                dj = _mm512_loadu_pd(d + j);
                const __mmask8 lt = _mm512_cmp_pd_mask(v2, dj, _CMP_LT_OQ);  // false for NaN (reached)
                if (lt) {
                    _mm256_mask_storeu_epi32(pred + j, lt, iv);
                    dj = _mm512_mask_blend_pd(lt, dj, v2);
                    unsigned me = _mm512_mask_cmp_pd_mask(lt, v2, vl, _CMP_EQ_OQ);
                    if (me) {
                        const unsigned mf2 = _mm512_mask_cmp_pd_mask((__mmask8)me, _mm512_loadu_pd(fpen + j), zero, _CMP_EQ_OQ);
                        if (mf2) {
                            const int je = j + __builtin_ctz(mf2);
                            return PassMin{lvl, lvl, je, je};
                        }
                        dj = _mm512_mask_blend_pd((__mmask8)me, dj, vnan);
                        while (me) {
                            rd.col[rd.n] = j + __builtin_ctz(me);
                            rd.lab[rd.n++] = lvl;
                            me &= me - 1;
                        }
                    }
                    _mm512_storeu_pd(d + j, dj);
                }
            }
            const __mmask8 lt2 = _mm512_cmp_pd_mask(dj, vmn, _CMP_LT_OQ);
            vmn = _mm512_mask_blend_pd(lt2, vmn, dj);
            vjm = _mm512_mask_blend_pd(lt2, vjm, jv);
            vmf = _mm512_mask_min_pd(vmf, (__mmask8)0xFF, _mm512_add_pd(dj, _mm512_loadu_pd(fpen + j)), vmf);  // NaN: keeps vmf
            jv = _mm512_add_pd(jv, eight);
        }
        alignas(64) double a[8], b[8], f[8];
        _mm512_store_pd(a, vmn);
        _mm512_store_pd(b, vjm);
        _mm512_store_pd(f, vmf);
        double mn = INF, mf = INF;
        int jm = -1;
        for (int k = 0; k < 8; ++k) {
            mf = f[k] < mf ? f[k] : mf;
            if (b[k] >= 0.0 && (a[k] < mn || (a[k] == mn && (int)b[k] < jm))) {
                mn = a[k];
                jm = (int)b[k];
            }
        }
        for (; j < m; ++j) {
            double dj;
            if (INIT) {
                dj = load<NEG>(row + j) - v[j];
                d[j] = dj;
                pred[j] = i;
            } else {
                dj = d[j];
                const double v2 = load<NEG>(row + j) - v[j] - h;
                if (v2 < dj) {
                    pred[j] = i;
                    if (v2 == lvl) {
                        if (fpen[j] == 0.0) return PassMin{lvl, lvl, j, j};
                        rd.col[rd.n] = j;
                        rd.lab[rd.n++] = lvl;
                        dj = NaN;
                    } else {
                        dj = v2;
                    }
                    d[j] = dj;
                }
            }
            if (dj < mn) {
                mn = dj;
                jm = j;
            }
            const double kf = dj + fpen[j];
            if (kf < mf) mf = kf;
        }
        return PassMin{mn, mf, jm, -1};
    }

    GZ_AVX512 static void reach_level(double* d, int m, double target, Ready& rd) {
        const __m512d t = _mm512_set1_pd(target);
        const __m512d vnan = _mm512_set1_pd(std::numeric_limits<double>::quiet_NaN());
        int j = 0;
        for (; j + 8 <= m; j += 8) {
            const __m512d dj = _mm512_loadu_pd(d + j);
            unsigned mk = _mm512_cmp_pd_mask(dj, t, _CMP_EQ_OQ);
            if (mk) {
                _mm512_mask_storeu_pd(d + j, (__mmask8)mk, vnan);
                while (mk) {
                    rd.col[rd.n] = j + __builtin_ctz(mk);
                    rd.lab[rd.n++] = target;
                    mk &= mk - 1;
                }
            }
        }
        for (; j < m; ++j) {
            if (d[j] == target) {
                d[j] = std::numeric_limits<double>::quiet_NaN();
                rd.col[rd.n] = j;
                rd.lab[rd.n++] = target;
            }
        }
    }

    GZ_AVX512 static int first_free_at(const double* d, const double* fpen, int m, double target) {
        const __m512d t = _mm512_set1_pd(target), zero = _mm512_setzero_pd();
        int j = 0;
        for (; j + 8 <= m; j += 8) {
            const __mmask8 hit = _mm512_mask_cmp_pd_mask(_mm512_cmp_pd_mask(_mm512_loadu_pd(d + j), t, _CMP_EQ_OQ),
                                                         _mm512_loadu_pd(fpen + j), zero, _CMP_EQ_OQ);
            if (hit) return j + __builtin_ctz((unsigned)hit);
        }
        for (; j < m; ++j) {
            if (fpen[j] == 0.0 && d[j] == target) return j;
        }
        return -1;
    }
};
#endif

// ---------------------------------------------------------------------------------
// Augmenting row reduction (Jonker-Volgenant), `passes` passes over the free rows.
// Keeps: reduced costs c[i][j] - v[j] >= u_i for every assigned row i, with equality at
// x[i]; v only decreases, and only on columns that are (and stay) assigned, so free
// columns keep their initial dual (which the rectangular case needs to be 0).
template <class K, bool NEG>
int augmenting_row_reduction(int n, int m, const double* c, Work& w, int numfree, int passes) {
    double* v = w.v;
    int* x = w.x;
    int* y = w.y;
    int* fr = w.freerows;
    for (int pass = 0; pass < passes && numfree > 0; ++pass) {
        int k = 0;
        const int prvnumfree = numfree;
        numfree = 0;
        // Bound the work of one pass: with floating point the strict decrease of v can
        // be tiny, so cap the number of immediate re-processings (the rest go to the
        // next pass or to the augmentation, which is exact either way).
        long long budget = (long long)n + 16;
        while (k < prvnumfree) {
            const int i = fr[k++];
            const Umins u = K::template umins<NEG>(c + (size_t)i * (size_t)m, v, m);
            if (u.j1 < 0) {  // the row has no allowed column at all
                fr[numfree++] = i;
                continue;
            }
            const double umin = u.u1, usub = u.u2;
            int j1 = u.j1;
            int i0 = y[j1];
            const bool strict = umin < usub;
            if (strict) {
                if (usub < INF) v[j1] -= (usub - umin);
            } else if (i0 >= 0) {
                // tie: take the second column instead (its reduced cost equals umin)
                j1 = u.j2;
                i0 = y[j1];
            }
            if (i0 >= 0) x[i0] = -1;
            x[i] = j1;
            y[j1] = i;
            if (i0 >= 0) {
                if (strict && usub < INF && --budget > 0) {
                    fr[--k] = i0;  // re-process the evicted row at once
                } else {
                    fr[numfree++] = i0;
                }
            }
        }
    }
    return numfree;
}

// ---------------------------------------------------------------------------------
// Augmentation: for each free row, a shortest path (Dijkstra on reduced costs) to a free
// column, then the dual update and the flip of the path. As in JV, the columns at the
// current distance are scanned in the order they were reached, and the search ends as soon
// as a free column is at that distance; each scan is one pass over a row in column order
// (contiguous, so the kernels vectorise it), reached columns carrying NaN in d.
template <class K, bool NEG>
int augment(int n, int m, const double* c, Work& w, int numfree) {
    (void)n;
    double* v = w.v;
    double* d = w.d;
    double* fpen = w.fpen;
    int* x = w.x;
    int* y = w.y;
    int* pred = w.pred;
    for (int j = 0; j < m; ++j) fpen[j] = y[j] < 0 ? 0.0 : INF;
    for (int f = 0; f < numfree; ++f) {
        const int freerow = w.freerows[f];
        Ready rd{w.col, w.dready, 0};
        PassMin p =
            K::template pass<NEG, true>(c + (size_t)freerow * (size_t)m, v, d, pred, fpen, m, freerow, 0.0, 0.0, rd);
        int low = 0, endofpath;
        double lvl = 0.0;
        for (;;) {
            if (low == rd.n) {  // every column at the current distance is scanned
                if (!(p.mn < INF)) return LSAP_INFEASIBLE;
                if (p.mnfree <= p.mn) {  // a free column is nearest: the path ends there
                    lvl = p.mnfree;
                    endofpath = K::first_free_at(d, fpen, m, lvl);
                    break;
                }
                lvl = p.mn;
                K::reach_level(d, m, lvl, rd);
            }
            const int j1 = rd.col[low++];
            const int i = y[j1];
            const double* row = c + (size_t)i * (size_t)m;
            const double h = load<NEG>(row + j1) - v[j1] - lvl;
            p = K::template pass<NEG, false>(row, v, d, pred, fpen, m, i, h, lvl, rd);
            if (p.jend >= 0) {
                endofpath = p.jend;
                break;
            }
        }
        for (int k = 0; k < rd.n; ++k) v[rd.col[k]] += rd.lab[k] - lvl;
        fpen[endofpath] = INF;
        int i;
        do {
            i = pred[endofpath];
            y[endofpath] = i;
            const int j1 = endofpath;
            endofpath = x[i];
            x[i] = j1;
        } while (i != freerow);
    }
    return LSAP_OK;
}

// Square n x n, n >= 2: column reduction, reduction transfer, ARR, augmentation.
template <class K, bool NEG>
int solve_square(int n, const double* c, Work& w) {
    double* v = w.v;
    int* x = w.x;
    int* y = w.y;
    int* matches = w.aux;
    int* imin = w.aux + n;
    for (int j = 0; j < n; ++j) {
        v[j] = INF;
        imin[j] = 0;
    }
    if (!column_minima<NEG>(n, c, v, imin, w.d)) return LSAP_INVALID;
    for (int j = 0; j < n; ++j) {
        if (!(v[j] < INF)) return LSAP_INFEASIBLE;  // a column with no allowed row
    }
    for (int i = 0; i < n; ++i) {
        matches[i] = 0;
        x[i] = -1;
    }
    for (int j = n - 1; j >= 0; --j) {
        const int i = imin[j];
        if (++matches[i] == 1) {
            x[i] = j;
            y[j] = i;
        } else if (v[j] < v[x[i]]) {
            const int j1 = x[i];
            x[i] = j;
            y[j] = i;
            y[j1] = -1;
        } else {
            y[j] = -1;
        }
    }
    int numfree = 0;
    for (int i = 0; i < n; ++i) {
        if (matches[i] == 0) {
            w.freerows[numfree++] = i;
        } else if (matches[i] == 1) {
            const int j1 = x[i];
            const double* row = c + (size_t)i * (size_t)n;
            const double mn = std::min(reduced_min<NEG>(row, v, 0, j1), reduced_min<NEG>(row, v, j1 + 1, n));
            if (mn < INF) v[j1] -= mn;
        }
    }
    numfree = augmenting_row_reduction<K, NEG>(n, n, c, w, numfree, ARR_PASSES);
    return augment<K, NEG>(n, n, c, w, numfree);
}

// Rectangular n < m: duals start at 0 (free columns must end with v = 0), a greedy
// row-minimum start, ARR, augmentation.
template <class K, bool NEG>
int solve_wide(int n, int m, const double* c, Work& w) {
    double* v = w.v;
    int* x = w.x;
    int* y = w.y;
    for (int j = 0; j < m; ++j) {
        v[j] = 0.0;
        y[j] = -1;
    }
    bool ok = true, infeasible = false;
    int numfree = 0;
    for (int i = 0; i < n; ++i) {
        const double* row = c + (size_t)i * (size_t)m;
        double mn = INF;
        int jm = -1;
        for (int j = 0; j < m; ++j) {
            const double z = load<NEG>(row + j);
            ok &= (z > -INF);
            if (z < mn) {
                mn = z;
                jm = j;
            }
        }
        if (jm < 0) {  // a row with no allowed column (reported after the validity scan)
            x[i] = -1;
            infeasible = true;
            continue;
        }
        if (y[jm] < 0) {
            x[i] = jm;
            y[jm] = i;
        } else {
            x[i] = -1;
            w.freerows[numfree++] = i;
        }
    }
    if (!ok) return LSAP_INVALID;
    if (infeasible) return LSAP_INFEASIBLE;
    numfree = augmenting_row_reduction<K, NEG>(n, m, c, w, numfree, ARR_PASSES);
    return augment<K, NEG>(n, m, c, w, numfree);
}

template <bool NEG>
int solve_square_any(int n, const double* c, Work& w) {
#if GZ_HAVE_AVX2
    if (g_simd >= SIMD_AVX512 && n >= AVX512_MIN_COLUMNS) return solve_square<Avx512Kernels, NEG>(n, c, w);
    if (g_simd >= SIMD_AVX2 && n >= SIMD_MIN_COLUMNS) return solve_square<Avx2Kernels, NEG>(n, c, w);
#endif
    return solve_square<ScalarKernels, NEG>(n, c, w);
}

template <bool NEG>
int solve_wide_any(int n, int m, const double* c, Work& w) {
#if GZ_HAVE_AVX2
    if (g_simd >= SIMD_AVX512 && m >= AVX512_MIN_COLUMNS) return solve_wide<Avx512Kernels, NEG>(n, m, c, w);
    if (g_simd >= SIMD_AVX2 && m >= SIMD_MIN_COLUMNS) return solve_wide<Avx2Kernels, NEG>(n, m, c, w);
#endif
    return solve_wide<ScalarKernels, NEG>(n, m, c, w);
}
// Tiny square problems with finite entries: exhaustive, no workspace.
template <bool NEG>
inline int solve_tiny(int n, const double* c, int* x) {
    if (n == 1) {
        x[0] = 0;
        return LSAP_OK;
    }
    if (n == 2) {
        const double a = load<NEG>(c) + load<NEG>(c + 3);
        const double b = load<NEG>(c + 1) + load<NEG>(c + 2);
        if (b < a) {
            x[0] = 1;
            x[1] = 0;
        } else {
            x[0] = 0;
            x[1] = 1;
        }
        return LSAP_OK;
    }
    // n == 3: the six permutations in lexicographic order; the first minimum wins.
    static const int P[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
    double e[9];
    for (int k = 0; k < 9; ++k) e[k] = load<NEG>(c + k);
    int best = 0;
    double bv = e[0] + e[4] + e[8];
    for (int p = 1; p < 6; ++p) {
        const double s = e[P[p][0]] + e[3 + P[p][1]] + e[6 + P[p][2]];
        if (s < bv) {
            bv = s;
            best = p;
        }
    }
    x[0] = P[best][0];
    x[1] = P[best][1];
    x[2] = P[best][2];
    return LSAP_OK;
}

// Finite entries with magnitudes small enough that sums of three cannot overflow.
template <bool NEG>
inline int classify_tiny(int count, const double* c) {
    int state = 0;  // 0 finite and moderate, 1 has inf or huge (general path), 2 invalid
    for (int k = 0; k < count; ++k) {
        const double z = load<NEG>(c + k);
        if (!(z > -INF)) return 2;
        if (!(std::fabs(z) < 1e300)) state = 1;
    }
    return state;
}

// Solve one n x m problem (row-major, contiguous) into x (the column of each row if
// n <= m; the row of each column if n > m, computed on a transposed copy).
// `trans` must hold n * m doubles when n > m.
template <bool NEG>
int solve_one(int n, int m, const double* c, int* x, Work& w, double* trans) {
    if (n == 0 || m == 0) return LSAP_OK;
    if (n == m && n <= 3) {
        const int cls = classify_tiny<NEG>(n * m, c);
        if (cls == 2) return LSAP_INVALID;
        if (cls == 0) return solve_tiny<NEG>(n, c, x);
    }
    int st;
    if (n > m) {
        // transpose (and negate) so that rows <= columns
        for (int i = 0; i < n; ++i) {
            const double* row = c + (size_t)i * (size_t)m;
            for (int j = 0; j < m; ++j) trans[(size_t)j * (size_t)n + i] = load<NEG>(row + j);
        }
        w.x = x;
        if (m == 1) {
            // one column: the best row (first minimum), after the validity scan
            double mn = INF;
            int im = -1;
            for (int i = 0; i < n; ++i) {
                const double z = trans[i];
                if (!(z > -INF)) return LSAP_INVALID;
                if (z < mn) {
                    mn = z;
                    im = i;
                }
            }
            if (im < 0) return LSAP_INFEASIBLE;
            x[0] = im;
            return LSAP_OK;
        }
        st = solve_wide_any<false>(m, n, trans, w);
        return st;
    }
    w.x = x;
    if (n == m) {
        if (n == 1) {
            const double z = load<NEG>(c);
            if (!(z > -INF)) return LSAP_INVALID;
            if (!(z < INF)) return LSAP_INFEASIBLE;
            x[0] = 0;
            return LSAP_OK;
        }
        st = solve_square_any<NEG>(n, c, w);
    } else {
        st = solve_wide_any<NEG>(n, m, c, w);
    }
    return st;
}

// Holds the workspace of a run of problems of one shape.
struct Solver {
    int n, m;
    Work w;
    void* block = nullptr;
    alignas(16) unsigned char stack[STACK_WORK_BYTES];
    double* trans = nullptr;
    std::vector<double> trans_heap;
    std::vector<int> xbuf;

    bool init(int n_, int m_) {
        n = n_;
        m = m_;
        const int r = std::min(n, m), cc = std::max(n, m);
        const size_t b = Work::bytes(r, cc);
        if (b <= sizeof(stack)) {
            block = stack;
        } else {
            w.heap = std::malloc(b);
            if (!w.heap) return false;
            block = w.heap;
        }
        w.carve(block, r, cc);
        if (n > m) {
            try {
                trans_heap.resize((size_t)n * (size_t)m);
            } catch (const std::bad_alloc&) {
                return false;
            }
            trans = trans_heap.data();
        }
        return true;
    }
    ~Solver() { std::free(w.heap); }

    // Solve and write sorted row indices and column indices (k = min(n, m) each).
    int run(const double* c, bool maximize, int64_t* rows, int64_t* cols) {
        const int k = std::min(n, m);
        if (k == 0) return LSAP_OK;
        int* x = w.freerows;  // placeholder, replaced below
        int local[3];
        if (n == m && n <= 3) {
            x = local;
        } else {
            if ((int)xbuf.size() < k) xbuf.resize(k);
            x = xbuf.data();
        }
        Work saved = w;
        const int st = maximize ? solve_one<true>(n, m, c, x, w, trans) : solve_one<false>(n, m, c, x, w, trans);
        w = saved;
        if (st != LSAP_OK) return st;
        if (n <= m) {
            for (int i = 0; i < k; ++i) {
                rows[i] = i;
                cols[i] = x[i];
            }
        } else {
            // x[j] is the row of column j: emit in row order
            std::vector<int> colof;
            int* cof;
            int small[64];
            if (n <= 64) {
                cof = small;
            } else {
                colof.assign(n, -1);
                cof = colof.data();
            }
            for (int i = 0; i < n; ++i) cof[i] = -1;
            for (int j = 0; j < m; ++j) cof[x[j]] = j;
            int t = 0;
            for (int i = 0; i < n; ++i) {
                if (cof[i] >= 0) {
                    rows[t] = i;
                    cols[t] = cof[i];
                    ++t;
                }
            }
        }
        return LSAP_OK;
    }
};

// ---------------------------------------------------------------------------------
// Sparse max-weight matching: rows may stay unmatched. Min-cost form with cost -w on the
// edges and an implicit zero-cost private column ("stay unmatched") for every row; all
// rows are then matched, and free columns keep dual 0. Dijkstra with a binary heap.

struct HeapItem {
    double d;
    int j;
};
struct HeapCmp {
    bool operator()(const HeapItem& a, const HeapItem& b) const { return a.d > b.d || (a.d == b.d && a.j > b.j); }
};

int sparse_max_weight_matching(int nr, int nc, const int64_t* indptr, const int64_t* indices, const double* wts,
                               int64_t* out) {
    const int ncol = nc + nr;  // real columns, then one private column per row
    std::vector<double> v(ncol, 0.0), d(ncol, INF);
    std::vector<int> y(ncol, -1), x(nr, -1), pred(ncol, -1), stamp(ncol, -1), done(ncol, -1);
    std::vector<int> touched;
    std::vector<HeapItem> heap;
    std::vector<int> freerows;
    // greedy start: each row takes its best edge if that column is free
    for (int i = 0; i < nr; ++i) {
        double best = 0.0;  // the private column costs 0
        int jb = nc + i;
        for (int64_t e = indptr[i]; e < indptr[i + 1]; ++e) {
            const double cst = -wts[e];
            if (cst < best) {
                best = cst;
                jb = (int)indices[e];
            }
        }
        if (y[jb] < 0) {
            y[jb] = i;
            x[i] = jb;
        } else {
            freerows.push_back(i);
        }
    }
    for (size_t fi = 0; fi < freerows.size(); ++fi) {
        const int f = freerows[fi];
        const int tag = (int)fi;
        touched.clear();
        heap.clear();
        auto relax = [&](int j, double nd, int i) {
            if (done[j] == tag) return;  // final already (rounding must not re-open it)
            if (stamp[j] != tag) {
                stamp[j] = tag;
                d[j] = INF;
                touched.push_back(j);
            }
            if (nd < d[j]) {
                d[j] = nd;
                pred[j] = i;
                heap.push_back({nd, j});
                std::push_heap(heap.begin(), heap.end(), HeapCmp());
            }
        };
        auto scan_row = [&](int i, double base) {
            // base = label of the matched column of i minus its reduced cost offset
            for (int64_t e = indptr[i]; e < indptr[i + 1]; ++e) {
                const int j = (int)indices[e];
                relax(j, base + (-wts[e]) - v[j], i);
            }
            const int pj = nc + i;
            relax(pj, base + 0.0 - v[pj], i);
        };
        scan_row(f, 0.0);
        int endj = -1;
        double dend = 0.0;
        std::vector<int>& finals = touched;  // finalized columns are those with done == tag
        while (!heap.empty()) {
            std::pop_heap(heap.begin(), heap.end(), HeapCmp());
            const HeapItem it = heap.back();
            heap.pop_back();
            if (done[it.j] == tag || it.d != d[it.j]) continue;
            done[it.j] = tag;
            if (y[it.j] < 0) {
                endj = it.j;
                dend = it.d;
                break;
            }
            const int i = y[it.j];
            // u_i = c(i, x_i) - v(x_i); label of row i = d(x_i); edges relax with d + c - v - u
            const int j0 = it.j;
            double cij0 = 0.0;
            if (j0 >= nc) {
                cij0 = 0.0;
            } else {
                for (int64_t e = indptr[i]; e < indptr[i + 1]; ++e) {
                    if ((int)indices[e] == j0) {
                        cij0 = -wts[e];
                        break;
                    }
                }
            }
            const double ui = cij0 - v[j0];
            scan_row(i, it.d - ui);
        }
        if (endj < 0) return LSAP_INFEASIBLE;  // cannot happen: every row has its private column
        for (int j : finals) {
            if (done[j] == tag && d[j] < dend) v[j] += d[j] - dend;
        }
        int i;
        int j = endj;
        do {
            i = pred[j];
            y[j] = i;
            const int nxt = x[i];
            x[i] = j;
            j = nxt;
        } while (i != f);
    }
    for (int i = 0; i < nr; ++i) out[i] = (x[i] >= 0 && x[i] < nc) ? x[i] : -1;
    return LSAP_OK;
}

// ---------------------------------------------------------------------------------
// Python bindings.

int set_status_error(int st) {
    if (st == LSAP_INFEASIBLE) {
        PyErr_SetString(PyExc_ValueError, "cost matrix is infeasible");
    } else if (st == LSAP_INVALID) {
        PyErr_SetString(PyExc_ValueError, "matrix contains invalid numeric entries");
    } else if (st == LSAP_NOMEM) {
        PyErr_NoMemory();
    }
    return -1;
}

// set_status_error's error for problem `p` of a batch: "problems[p]: <the message>".
int set_batch_error(int st, npy_intp p) {
    if (st == LSAP_NOMEM) return set_status_error(st);
    const char* what = st == LSAP_INFEASIBLE ? "cost matrix is infeasible" : "matrix contains invalid numeric entries";
    PyErr_Format(PyExc_ValueError, "problems[%zd]: %s", (Py_ssize_t)p, what);
    return -1;
}

// Parse (cost_matrix, maximize=False) like PyArg_ParseTupleAndKeywords("O|p").
int parse_args(PyObject* const* args, Py_ssize_t nargs, PyObject* kwnames, const char* first, PyObject** obj,
               int* maximize) {
    PyObject* o = nullptr;
    PyObject* mx = nullptr;
    if (nargs > 2) {
        Py_ssize_t total = nargs + (kwnames ? PyTuple_GET_SIZE(kwnames) : 0);
        PyErr_Format(PyExc_TypeError, "function takes at most 2 arguments (%zd given)", total);
        return -1;
    }
    if (nargs >= 1) o = args[0];
    if (nargs >= 2) mx = args[1];
    if (kwnames) {
        const Py_ssize_t nk = PyTuple_GET_SIZE(kwnames);
        if (nargs + nk > 2) {
            PyErr_Format(PyExc_TypeError, "function takes at most 2 arguments (%zd given)", nargs + nk);
            return -1;
        }
        for (Py_ssize_t k = 0; k < nk; ++k) {
            PyObject* key = PyTuple_GET_ITEM(kwnames, k);
            PyObject* val = args[nargs + k];
            if (PyUnicode_CompareWithASCIIString(key, first) == 0) {
                if (o) {
                    PyErr_Format(PyExc_TypeError, "argument for function given by name ('%s') and position (1)", first);
                    return -1;
                }
                o = val;
            } else if (PyUnicode_CompareWithASCIIString(key, "maximize") == 0) {
                if (mx) {
                    PyErr_SetString(PyExc_TypeError, "argument for function given by name ('maximize') and position (2)");
                    return -1;
                }
                mx = val;
            } else {
                PyErr_Format(PyExc_TypeError, "'%U' is an invalid keyword argument for this function", key);
                return -1;
            }
        }
    }
    if (!o) {
        PyErr_Format(PyExc_TypeError, "function missing required argument '%s' (pos 1)", first);
        return -1;
    }
    *obj = o;
    *maximize = 0;
    if (mx) {
        if (mx == Py_True) {
            *maximize = 1;
        } else if (mx != Py_False) {
            const int t = PyObject_IsTrue(mx);
            if (t < 0) return -1;
            *maximize = t;
        }
    }
    return 0;
}

// A C-contiguous, aligned, native float64 array of `obj` (a new reference): the object
// itself when it already is one (no copy), else numpy's safe conversion as in scipy.
PyArrayObject* as_double_array(PyObject* obj) {
    if (PyArray_CheckExact(obj)) {
        PyArrayObject* a = reinterpret_cast<PyArrayObject*>(obj);
        if (PyArray_TYPE(a) == NPY_DOUBLE && PyArray_ISCARRAY_RO(a) && PyArray_ISNOTSWAPPED(a)) {
            Py_INCREF(obj);
            return a;
        }
    }
    return reinterpret_cast<PyArrayObject*>(
        PyArray_FromAny(obj, PyArray_DescrFromType(NPY_DOUBLE), 0, 0, NPY_ARRAY_CARRAY_RO, nullptr));
}

bool dims_fit(npy_intp n, npy_intp m) {
    return n < (npy_intp)INT_MAX / 4 && m < (npy_intp)INT_MAX / 4;
}

PyObject* new_int64(int nd, npy_intp* dims) { return PyArray_SimpleNew(nd, dims, NPY_INT64); }

PyObject* py_linear_sum_assignment(PyObject*, PyObject* const* args, Py_ssize_t nargs, PyObject* kwnames) {
    PyObject* obj;
    int maximize;
    if (parse_args(args, nargs, kwnames, "cost_matrix", &obj, &maximize) < 0) return nullptr;
    PyArrayObject* arr = as_double_array(obj);
    if (!arr) return nullptr;
    if (PyArray_NDIM(arr) != 2) {
        PyErr_Format(PyExc_ValueError, "expected a matrix (2-D array), got a %d array", PyArray_NDIM(arr));
        Py_DECREF(arr);
        return nullptr;
    }
    const npy_intp n = PyArray_DIM(arr, 0), m = PyArray_DIM(arr, 1);
    if (!dims_fit(n, m)) {
        Py_DECREF(arr);
        PyErr_SetString(PyExc_ValueError, "cost matrix is too large for the native solver");
        return nullptr;
    }
    npy_intp k = n < m ? n : m;
    PyObject* a = new_int64(1, &k);
    PyObject* b = a ? new_int64(1, &k) : nullptr;
    PyObject* res = nullptr;
    if (!b) {
        Py_XDECREF(a);
        Py_DECREF(arr);
        return nullptr;
    }
    const double* c = static_cast<const double*>(PyArray_DATA(arr));
    int64_t* rp = static_cast<int64_t*>(PyArray_DATA(reinterpret_cast<PyArrayObject*>(a)));
    int64_t* cp = static_cast<int64_t*>(PyArray_DATA(reinterpret_cast<PyArrayObject*>(b)));
    int st;
    {
        Solver s;
        if (!s.init((int)n, (int)m)) {
            st = LSAP_NOMEM;
        } else if (n * m >= GIL_RELEASE_ENTRIES) {
            Py_BEGIN_ALLOW_THREADS
            st = s.run(c, maximize != 0, rp, cp);
            Py_END_ALLOW_THREADS
        } else {
            st = s.run(c, maximize != 0, rp, cp);
        }
    }
    Py_DECREF(arr);
    if (st != LSAP_OK) {
        set_status_error(st);
        Py_DECREF(a);
        Py_DECREF(b);
        return nullptr;
    }
    res = PyTuple_New(2);
    if (!res) {
        Py_DECREF(a);
        Py_DECREF(b);
        return nullptr;
    }
    PyTuple_SET_ITEM(res, 0, a);
    PyTuple_SET_ITEM(res, 1, b);
    return res;
}

PyObject* py_linear_sum_assignment_batch(PyObject*, PyObject* const* args, Py_ssize_t nargs, PyObject* kwnames) {
    PyObject* obj;
    int maximize;
    if (parse_args(args, nargs, kwnames, "costs", &obj, &maximize) < 0) return nullptr;
    PyArrayObject* arr = as_double_array(obj);
    if (!arr) return nullptr;
    if (PyArray_NDIM(arr) != 3) {
        PyErr_Format(PyExc_ValueError, "expected a stack of matrices (3-D array), got a %d-D array", PyArray_NDIM(arr));
        Py_DECREF(arr);
        return nullptr;
    }
    const npy_intp B = PyArray_DIM(arr, 0), n = PyArray_DIM(arr, 1), m = PyArray_DIM(arr, 2);
    if (!dims_fit(n, m)) {
        Py_DECREF(arr);
        PyErr_SetString(PyExc_ValueError, "cost matrices are too large for the native solver");
        return nullptr;
    }
    npy_intp dims[2] = {B, n < m ? n : m};
    PyObject* a = new_int64(2, dims);
    PyObject* b = a ? new_int64(2, dims) : nullptr;
    if (!b) {
        Py_XDECREF(a);
        Py_DECREF(arr);
        return nullptr;
    }
    const double* c = static_cast<const double*>(PyArray_DATA(arr));
    int64_t* rp = static_cast<int64_t*>(PyArray_DATA(reinterpret_cast<PyArrayObject*>(a)));
    int64_t* cp = static_cast<int64_t*>(PyArray_DATA(reinterpret_cast<PyArrayObject*>(b)));
    const npy_intp k = dims[1];
    int st = LSAP_OK;
    npy_intp failed = -1;  // the problem that failed (its index names it in the error)
    Solver* s = new (std::nothrow) Solver();
    if (!s || !s->init((int)n, (int)m)) {
        st = LSAP_NOMEM;
    } else {
        const bool release = B * n * m >= GIL_RELEASE_ENTRIES;
        PyThreadState* ts = release ? PyEval_SaveThread() : nullptr;
        const size_t stride = (size_t)n * (size_t)m;
        if (n == m && n == 3) {
            // the common tiny case, with no per-problem dispatch
            for (npy_intp p = 0; p < B && st == LSAP_OK; ++p) {
                const double* cm = c + (size_t)p * stride;
                int x[3];
                int cls = maximize ? classify_tiny<true>(9, cm) : classify_tiny<false>(9, cm);
                if (cls == 2) {
                    st = LSAP_INVALID;
                    failed = p;
                    break;
                }
                if (cls == 0) {
                    if (maximize) solve_tiny<true>(3, cm, x); else solve_tiny<false>(3, cm, x);
                    int64_t* r = rp + p * 3;
                    int64_t* q = cp + p * 3;
                    r[0] = 0; r[1] = 1; r[2] = 2;
                    q[0] = x[0]; q[1] = x[1]; q[2] = x[2];
                } else {
                    st = s->run(cm, maximize != 0, rp + p * k, cp + p * k);
                    if (st != LSAP_OK) failed = p;
                }
            }
        } else {
            for (npy_intp p = 0; p < B && st == LSAP_OK; ++p) {
                st = s->run(c + (size_t)p * stride, maximize != 0, rp + p * k, cp + p * k);
                if (st != LSAP_OK) failed = p;
            }
        }
        if (ts) PyEval_RestoreThread(ts);
    }
    delete s;
    Py_DECREF(arr);
    if (st != LSAP_OK) {
        if (failed >= 0) set_batch_error(st, failed); else set_status_error(st);
        Py_DECREF(a);
        Py_DECREF(b);
        return nullptr;
    }
    PyObject* res = PyTuple_New(2);
    if (!res) {
        Py_DECREF(a);
        Py_DECREF(b);
        return nullptr;
    }
    PyTuple_SET_ITEM(res, 0, a);
    PyTuple_SET_ITEM(res, 1, b);
    return res;
}

// sparse_max_weight_matching(n_rows, n_cols, indptr, indices, weights) -> col of each row (-1)
PyObject* py_sparse_max_weight_matching(PyObject*, PyObject* args) {
    Py_ssize_t nr, nc;
    PyObject *o_ptr, *o_idx, *o_w;
    if (!PyArg_ParseTuple(args, "nnOOO:sparse_max_weight_matching", &nr, &nc, &o_ptr, &o_idx, &o_w)) return nullptr;
    if (nr < 0 || nc < 0 || !dims_fit(nr + nc, 0)) {
        PyErr_Format(PyExc_ValueError, "n_rows, n_cols: expected non-negative sizes, got %zd, %zd", nr, nc);
        return nullptr;
    }
    PyArrayObject* ptr = reinterpret_cast<PyArrayObject*>(
        PyArray_FromAny(o_ptr, PyArray_DescrFromType(NPY_INT64), 1, 1, NPY_ARRAY_CARRAY_RO, nullptr));
    PyArrayObject* idx = ptr ? reinterpret_cast<PyArrayObject*>(PyArray_FromAny(
                                   o_idx, PyArray_DescrFromType(NPY_INT64), 1, 1, NPY_ARRAY_CARRAY_RO, nullptr))
                             : nullptr;
    PyArrayObject* w = idx ? reinterpret_cast<PyArrayObject*>(PyArray_FromAny(
                                 o_w, PyArray_DescrFromType(NPY_DOUBLE), 1, 1, NPY_ARRAY_CARRAY_RO, nullptr))
                           : nullptr;
    PyObject* out = nullptr;
    if (!w) goto done;
    {
        const int64_t* p = static_cast<const int64_t*>(PyArray_DATA(ptr));
        const int64_t* ix = static_cast<const int64_t*>(PyArray_DATA(idx));
        const double* wt = static_cast<const double*>(PyArray_DATA(w));
        const npy_intp ne = PyArray_DIM(idx, 0);
        if (PyArray_DIM(ptr, 0) != nr + 1 || PyArray_DIM(w, 0) != ne || p[0] != 0 || p[nr] != ne) {
            PyErr_SetString(PyExc_ValueError, "indptr, indices, weights: expected a CSR structure of n_rows rows");
            goto done;
        }
        for (npy_intp i = 0; i < nr; ++i) {
            if (p[i + 1] < p[i]) {
                PyErr_SetString(PyExc_ValueError, "indptr: expected a non-decreasing array");
                goto done;
            }
        }
        for (npy_intp e = 0; e < ne; ++e) {
            if (ix[e] < 0 || ix[e] >= nc) {
                PyErr_Format(PyExc_ValueError, "indices: expected column indices in [0, %zd), got %lld", nc,
                             (long long)ix[e]);
                goto done;
            }
            if (!std::isfinite(wt[e])) {
                PyErr_SetString(PyExc_ValueError, "weights: expected finite numbers");
                goto done;
            }
        }
        npy_intp dim = nr;
        out = new_int64(1, &dim);
        if (!out) goto done;
        int64_t* op = static_cast<int64_t*>(PyArray_DATA(reinterpret_cast<PyArrayObject*>(out)));
        int st;
        Py_BEGIN_ALLOW_THREADS
        try {
            st = sparse_max_weight_matching((int)nr, (int)nc, p, ix, wt, op);
        } catch (const std::bad_alloc&) {
            st = LSAP_NOMEM;
        }
        Py_END_ALLOW_THREADS
        if (st != LSAP_OK) {
            set_status_error(st);
            Py_CLEAR(out);
        }
    }
done:
    Py_XDECREF(ptr);
    Py_XDECREF(idx);
    Py_XDECREF(w);
    return out;
}

// Connected components of an undirected bipartite graph: nodes 0..nr-1 are the rows,
// nr..nr+nc-1 the columns, edge e joins row rows[e] and column cols[e]. Union-find with
// path halving; components are then numbered in the order of their smallest node, which
// is exactly the labelling of scipy.sparse.csgraph.connected_components (a search started
// from each unlabelled node in order), so the two are interchangeable.
int64_t bipartite_components(int64_t nr, int64_t nc, const int64_t* rows, const int64_t* cols, npy_intp ne,
                             int64_t* label) {
    const int64_t n = nr + nc;
    std::vector<int64_t> parent(static_cast<size_t>(n));
    for (int64_t v = 0; v < n; ++v) parent[v] = v;
    auto find = [&parent](int64_t v) {
        while (parent[v] != v) {
            parent[v] = parent[parent[v]];
            v = parent[v];
        }
        return v;
    };
    for (npy_intp e = 0; e < ne; ++e) {
        int64_t a = find(rows[e]), b = find(nr + cols[e]);
        if (a != b) {
            if (a < b) std::swap(a, b);
            parent[a] = b;  // the smaller node becomes the root
        }
    }
    int64_t count = 0;
    for (int64_t v = 0; v < n; ++v) {
        const int64_t r = find(v);
        label[v] = (r == v) ? count++ : label[r];  // a root is its component's smallest node
    }
    return count;
}

PyObject* py_bipartite_components(PyObject*, PyObject* args) {
    Py_ssize_t nr, nc;
    PyObject *o_rows, *o_cols;
    if (!PyArg_ParseTuple(args, "nnOO:bipartite_components", &nr, &nc, &o_rows, &o_cols)) return nullptr;
    if (nr < 0 || nc < 0 || !dims_fit(nr + nc, 0)) {
        PyErr_Format(PyExc_ValueError, "n_rows, n_cols: expected non-negative sizes, got %zd, %zd", nr, nc);
        return nullptr;
    }
    PyArrayObject* r = reinterpret_cast<PyArrayObject*>(
        PyArray_FromAny(o_rows, PyArray_DescrFromType(NPY_INT64), 1, 1, NPY_ARRAY_CARRAY_RO, nullptr));
    PyArrayObject* c = r ? reinterpret_cast<PyArrayObject*>(PyArray_FromAny(
                               o_cols, PyArray_DescrFromType(NPY_INT64), 1, 1, NPY_ARRAY_CARRAY_RO, nullptr))
                         : nullptr;
    PyObject* out = nullptr;
    PyObject* lab = nullptr;
    if (!c) goto done;
    {
        const int64_t* rp = static_cast<const int64_t*>(PyArray_DATA(r));
        const int64_t* cp = static_cast<const int64_t*>(PyArray_DATA(c));
        const npy_intp ne = PyArray_DIM(r, 0);
        if (PyArray_DIM(c, 0) != ne) {
            PyErr_Format(PyExc_ValueError, "rows, cols: expected two arrays of one length, got %zd, %zd",
                         (Py_ssize_t)ne, (Py_ssize_t)PyArray_DIM(c, 0));
            goto done;
        }
        for (npy_intp e = 0; e < ne; ++e) {
            if (rp[e] < 0 || rp[e] >= nr || cp[e] < 0 || cp[e] >= nc) {
                PyErr_Format(PyExc_ValueError, "rows, cols: expected indices in [0, %zd) x [0, %zd), got (%lld, %lld)",
                             nr, nc, (long long)rp[e], (long long)cp[e]);
                goto done;
            }
        }
        npy_intp dim = nr + nc;
        lab = new_int64(1, &dim);
        if (!lab) goto done;
        int64_t* lp = static_cast<int64_t*>(PyArray_DATA(reinterpret_cast<PyArrayObject*>(lab)));
        int64_t count = 0;
        bool nomem = false;
        try {
            count = bipartite_components(nr, nc, rp, cp, ne, lp);
        } catch (const std::bad_alloc&) {
            nomem = true;
        }
        if (nomem) {
            PyErr_NoMemory();
            goto done;
        }
        out = Py_BuildValue("(LO)", (long long)count, lab);
    }
done:
    Py_XDECREF(r);
    Py_XDECREF(c);
    Py_XDECREF(lab);
    return out;
}

const char* simd_name(int s) { return s == SIMD_AVX512 ? "avx512" : s == SIMD_AVX2 ? "avx2" : "none"; }

// _simd() -> the name of the kernels in use; _set_simd(name) -> the previous name. For the
// tests, which run both kernel sets against the same oracles; not thread-safe with solves.
PyObject* py_simd(PyObject*, PyObject*) { return PyUnicode_FromString(simd_name(g_simd)); }

PyObject* py_set_simd(PyObject*, PyObject* arg) {
    const char* name = PyUnicode_Check(arg) ? PyUnicode_AsUTF8(arg) : nullptr;
    if (!name) {
        PyErr_SetString(PyExc_TypeError, "_set_simd: expected a str");
        return nullptr;
    }
    int want;
    if (std::strcmp(name, "none") == 0) {
        want = SIMD_NONE;
    } else if (std::strcmp(name, "avx2") == 0 && detect_simd() >= SIMD_AVX2) {
        want = SIMD_AVX2;
    } else if (std::strcmp(name, "avx512") == 0 && detect_simd() >= SIMD_AVX512) {
        want = SIMD_AVX512;
    } else {
        PyErr_Format(PyExc_ValueError, "_set_simd: expected 'none' or a kernel set this CPU runs (up to %s), got %R",
                     simd_name(detect_simd()), arg);
        return nullptr;
    }
    PyObject* prev = PyUnicode_FromString(simd_name(g_simd));
    if (prev) g_simd = want;
    return prev;
}

PyMethodDef methods[] = {
    // Each docstring starts with its text signature ("name($module, ...)\n--\n\n", CPython's
    // __text_signature__ convention), so inspect.signature works on the compiled functions.
    {"_simd", py_simd, METH_NOARGS,
     "_simd($module, /)\n--\n\n"
     "The name of the dense solver's kernels in use ('avx512', 'avx2' or 'none')."},
    {"_set_simd", py_set_simd, METH_O,
     "_set_simd($module, name, /)\n--\n\n"
     "Use the 'none' (portable), 'avx2' or 'avx512' kernels (tests); returns the previous name."},
    {"linear_sum_assignment", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)(void)>(py_linear_sum_assignment)),
     METH_FASTCALL | METH_KEYWORDS,
     "linear_sum_assignment($module, /, cost_matrix, maximize=False)\n--\n\n"
     "Solve the (rectangular) linear sum assignment problem: a drop-in for\n"
     "scipy.optimize.linear_sum_assignment with the same arguments, return values\n"
     "(row_ind, col_ind: int64 arrays, rows sorted) and error messages. The assignment is\n"
     "optimal; where several are (ties), it may be another one than scipy's, of the same\n"
     "total cost. +inf (or -inf when maximising) forbids a pair."},
    {"linear_sum_assignment_batch",
     reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)(void)>(py_linear_sum_assignment_batch)),
     METH_FASTCALL | METH_KEYWORDS,
     "linear_sum_assignment_batch($module, /, costs, maximize=False)\n--\n\n"
     "Solve a stack costs[B, n, m] of problems in one call; returns (rows, cols), int64 of\n"
     "shape (B, min(n, m)), each row of them what linear_sum_assignment returns (ties: see\n"
     "there). An infeasible or invalid problem raises ValueError naming it: 'problems[3]: ...'."},
    {"sparse_max_weight_matching", reinterpret_cast<PyCFunction>(py_sparse_max_weight_matching), METH_VARARGS,
     "sparse_max_weight_matching($module, n_rows, n_cols, indptr, indices, weights, /)\n--\n\n"
     "Maximum-weight matching of a sparse bipartite graph in CSR form (rows may stay\n"
     "unmatched); returns the column of each row as int64, -1 for an unmatched row."},
    {"bipartite_components", reinterpret_cast<PyCFunction>(py_bipartite_components), METH_VARARGS,
     "bipartite_components($module, n_rows, n_cols, rows, cols, /)\n--\n\n"
     "Connected components of the bipartite graph with edges (rows[e], cols[e]); returns\n"
     "(n_components, labels): labels[i] for row i, labels[n_rows + j] for column j (int64),\n"
     "numbered in the order of each component's smallest node, as\n"
     "scipy.sparse.csgraph.connected_components numbers them."},
    {nullptr, nullptr, 0, nullptr}};

PyModuleDef moduledef = {PyModuleDef_HEAD_INIT, "_native",
                         "Compiled linear-assignment solvers of gazesel.assign (see gazesel/assign/_native.cpp).", -1,
                         methods, nullptr, nullptr, nullptr, nullptr};

}  // namespace

PyMODINIT_FUNC PyInit__native(void) {
    import_array();
    g_simd = detect_simd();
    return PyModule_Create(&moduledef);
}
