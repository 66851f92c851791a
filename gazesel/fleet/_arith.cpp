// gazesel.fleet._arith: the selection server's compiled per-report arithmetic.
//
// gazesel.fleet.aggregate.ScoreAggregator keeps, for every (robot, identity) cell, the sum of
// the non-negative scores of the stored reports (wsum) and how many reports track the cell
// (wtot); the mean is wsum / wtot (gazesel.scoring.aggregate's). Its reference path does this
// with numpy; these two functions are its compiled path: one pass over a report's cells
// instead of numpy temporaries, and the candidate pairs of the selection without the dense
// mean. Every operation is the one numpy performs on the reference path (the same IEEE double
// operations in the same order), so the sums, the means and the selections are bit for bit
// those of the reference (tests/test_server_fast.py).
//
// A report's contribution to a cell with score s: w = max(s, 0) (numpy's maximum: +0 for -0)
// to wsum, t = (s >= 0 ? 1 : 0) to wtot.

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

#include <algorithm>
#include <cstring>
#include <new>
#include <vector>

namespace {

struct Acc {
    double* wsum;
    double* wtot;
    npy_intp nr, nc;  // the accumulators' shape
};

bool get_acc(PyObject* o_sum, PyObject* o_tot, Acc* acc) {
    for (PyObject* o : {o_sum, o_tot}) {
        if (!PyArray_Check(o)) {
            PyErr_SetString(PyExc_TypeError, "wsum, wtot: expected numpy arrays");
            return false;
        }
        PyArrayObject* a = reinterpret_cast<PyArrayObject*>(o);
        if (PyArray_NDIM(a) != 2 || PyArray_TYPE(a) != NPY_DOUBLE || !PyArray_ISCARRAY(a) || !PyArray_ISNOTSWAPPED(a)) {
            PyErr_SetString(PyExc_TypeError, "wsum, wtot: expected writeable C-contiguous 2-D float64 arrays");
            return false;
        }
    }
    PyArrayObject* s = reinterpret_cast<PyArrayObject*>(o_sum);
    PyArrayObject* t = reinterpret_cast<PyArrayObject*>(o_tot);
    if (PyArray_DIM(s, 0) != PyArray_DIM(t, 0) || PyArray_DIM(s, 1) != PyArray_DIM(t, 1)) {
        PyErr_SetString(PyExc_ValueError, "wsum, wtot: expected arrays of one shape");
        return false;
    }
    acc->wsum = static_cast<double*>(PyArray_DATA(s));
    acc->wtot = static_cast<double*>(PyArray_DATA(t));
    acc->nr = PyArray_DIM(s, 0);
    acc->nc = PyArray_DIM(s, 1);
    return true;
}

// A 1-D intp index array whose entries are in [lo, n); nullptr with an error otherwise.
const npy_intp* get_index(PyObject* o, npy_intp lo, npy_intp n, const char* name, npy_intp* size) {
    if (!PyArray_Check(o)) {
        PyErr_Format(PyExc_TypeError, "%s: expected a numpy array of indices", name);
        return nullptr;
    }
    PyArrayObject* a = reinterpret_cast<PyArrayObject*>(o);
    if (PyArray_NDIM(a) != 1 || PyArray_TYPE(a) != NPY_INTP || !PyArray_ISCARRAY_RO(a) || !PyArray_ISNOTSWAPPED(a)) {
        PyErr_Format(PyExc_TypeError, "%s: expected a C-contiguous 1-D intp array", name);
        return nullptr;
    }
    const npy_intp* p = static_cast<const npy_intp*>(PyArray_DATA(a));
    *size = PyArray_DIM(a, 0);
    for (npy_intp k = 0; k < *size; ++k) {
        if (p[k] < lo || p[k] >= n) {
            PyErr_Format(PyExc_ValueError, "%s: expected indices in [%zd, %zd), got %zd", name, (Py_ssize_t)lo,
                         (Py_ssize_t)n, (Py_ssize_t)p[k]);
            return nullptr;
        }
    }
    return p;
}

// A C-contiguous float64 (nr, nc) array of `o` (new reference; a copy only when `o` is not one).
PyArrayObject* get_block(PyObject* o, npy_intp nr, npy_intp nc, const char* name) {
    PyArrayObject* a = reinterpret_cast<PyArrayObject*>(
        PyArray_FromAny(o, PyArray_DescrFromType(NPY_DOUBLE), 0, 0, NPY_ARRAY_CARRAY_RO, nullptr));
    if (!a) return nullptr;
    if (PyArray_NDIM(a) != 2 || PyArray_DIM(a, 0) != nr || PyArray_DIM(a, 1) != nc) {
        PyErr_Format(PyExc_ValueError, "%s: expected a (%zd, %zd) array", name, (Py_ssize_t)nr, (Py_ssize_t)nc);
        Py_DECREF(a);
        return nullptr;
    }
    return a;
}

inline double positive_part(double s) { return s > 0.0 ? s : 0.0; }

// fleet_accumulate(wsum, wtot, rows, cols, scores, old, sign) -> None
//   old is None: wsum[rows x cols] += sign * w(scores), wtot[...] += sign * t(scores)
//   (numpy: acc += -w for sign -1); else wsum += w(scores) - w(old), wtot += t(scores) - t(old).
PyObject* py_fleet_accumulate(PyObject*, PyObject* const* args, Py_ssize_t nargs) {
    if (nargs != 7) {
        PyErr_Format(PyExc_TypeError, "fleet_accumulate: expected 7 arguments, got %zd", nargs);
        return nullptr;
    }
    Acc acc;
    if (!get_acc(args[0], args[1], &acc)) return nullptr;
    npy_intp nr, nc;
    const npy_intp* rows = get_index(args[2], 0, acc.nr, "rows", &nr);
    if (!rows) return nullptr;
    const npy_intp* cols = get_index(args[3], 0, acc.nc, "cols", &nc);
    if (!cols) return nullptr;
    const double sign = PyFloat_AsDouble(args[6]);
    if (sign == -1.0 && PyErr_Occurred()) return nullptr;
    if (sign != 1.0 && sign != -1.0) {
        PyErr_Format(PyExc_ValueError, "sign: expected 1.0 or -1.0, got %R", args[6]);
        return nullptr;
    }
    PyArrayObject* s = get_block(args[4], nr, nc, "scores");
    if (!s) return nullptr;
    PyArrayObject* o = nullptr;
    if (args[5] != Py_None) {
        o = get_block(args[5], nr, nc, "old");
        if (!o) {
            Py_DECREF(s);
            return nullptr;
        }
    }
    const double* sp = static_cast<const double*>(PyArray_DATA(s));
    const double* op = o ? static_cast<const double*>(PyArray_DATA(o)) : nullptr;
    // consecutive columns (the common case): the compiler vectorises the unit-stride loops
    const bool run = nc > 0 && cols[nc - 1] - cols[0] == nc - 1 &&
                     std::adjacent_find(cols, cols + nc, [](npy_intp a, npy_intp b) { return b != a + 1; }) == cols + nc;
    for (npy_intp i = 0; i < nr; ++i) {
        double* rs = acc.wsum + rows[i] * acc.nc;
        double* rt = acc.wtot + rows[i] * acc.nc;
        const double* a = sp + i * nc;
        if (run) {
            double* us = rs + cols[0];
            double* ut = rt + cols[0];
            if (op) {
                const double* b = op + i * nc;
                bool changed = false;
                for (npy_intp j = 0; j < nc; ++j) {
                    us[j] += positive_part(a[j]) - positive_part(b[j]);
                    changed |= (a[j] >= 0.0) != (b[j] >= 0.0);
                }
                if (changed) {  // the tracked cells rarely change: then wtot stays as it is
                    for (npy_intp j = 0; j < nc; ++j) {
                        const bool ta = a[j] >= 0.0, tb = b[j] >= 0.0;
                        if (ta != tb) ut[j] += (ta ? 1.0 : 0.0) - (tb ? 1.0 : 0.0);
                    }
                }
            } else {
                for (npy_intp j = 0; j < nc; ++j) {
                    us[j] += sign * positive_part(a[j]);
                    if (a[j] >= 0.0) ut[j] += sign;
                }
            }
        } else if (op) {
            const double* b = op + i * nc;
            for (npy_intp j = 0; j < nc; ++j) {
                rs[cols[j]] += positive_part(a[j]) - positive_part(b[j]);
                const bool ta = a[j] >= 0.0, tb = b[j] >= 0.0;
                if (ta != tb) rt[cols[j]] += (ta ? 1.0 : 0.0) - (tb ? 1.0 : 0.0);
            }
        } else {
            for (npy_intp j = 0; j < nc; ++j) {
                rs[cols[j]] += sign * positive_part(a[j]);
                if (a[j] >= 0.0) rt[cols[j]] += sign;
            }
        }
    }
    Py_DECREF(s);
    Py_XDECREF(o);
    Py_RETURN_NONE;
}

// fleet_candidates(wsum, wtot, rows, cols, threshold, paper, c, h, boost_rows, boost_cols)
//   -> (disjoint, i, j, mean, weight, admissible)
// The mean over the live robots' rows (rows[i] = -1: a robot nobody scores) and the columns
// in `cols` order: mean = min(wsum / wtot, 100) where wtot > 1e-9, else -1 (numpy: divide,
// then minimum). Its weight: the mean, or with hysteresis (c > 0) mean * c where mean >= 0,
// (mean + h) * c on the boosted cells (boost_rows[k], boost_cols[k]: the current selection,
// positions in rows / cols) where mean > 0, then min(., 100).
// A cell is a candidate when weight > 0 (paper order) or weight > 0 and weight >= threshold
// (mask order): what gazesel.assign.select calls candidate on the dense matrix. Returns the
// candidates in row-major order (intp i, j; float64 mean, weight; bool admissible =
// weight > 0 and weight >= threshold) and whether no row and no column has two of them.
PyObject* py_fleet_candidates(PyObject*, PyObject* const* args, Py_ssize_t nargs) {
    if (nargs != 10) {
        PyErr_Format(PyExc_TypeError, "fleet_candidates: expected 10 arguments, got %zd", nargs);
        return nullptr;
    }
    Acc acc;
    if (!get_acc(args[0], args[1], &acc)) return nullptr;
    npy_intp nr, nc, nb, nb2;
    const npy_intp* rows = get_index(args[2], -1, acc.nr, "rows", &nr);
    if (!rows) return nullptr;
    const npy_intp* cols = get_index(args[3], 0, acc.nc, "cols", &nc);
    if (!cols) return nullptr;
    const double t = PyFloat_AsDouble(args[4]);
    if (t == -1.0 && PyErr_Occurred()) return nullptr;
    const int paper = PyObject_IsTrue(args[5]);
    if (paper < 0) return nullptr;
    const double c = PyFloat_AsDouble(args[6]);
    if (c == -1.0 && PyErr_Occurred()) return nullptr;
    const double h = PyFloat_AsDouble(args[7]);
    if (h == -1.0 && PyErr_Occurred()) return nullptr;
    const npy_intp* brow = get_index(args[8], 0, nr, "boost_rows", &nb);
    if (!brow) return nullptr;
    const npy_intp* bcol = get_index(args[9], 0, nc, "boost_cols", &nb2);
    if (!bcol) return nullptr;
    if (nb != nb2) {
        PyErr_SetString(PyExc_ValueError, "boost_rows, boost_cols: expected two arrays of one length");
        return nullptr;
    }
    const bool hyst = c > 0.0;
    // No candidate has a mean below t (mask order, plain weights) or t / c (with hysteresis,
    // a cell that is not boosted: w = m * c); `floor` is that bound lowered by a relative
    // 1e-9, far more than the rounding of a division or a product, so a cell with
    // sum < floor * tot cannot be a candidate. The paper order takes any mean > 0: no floor.
    const double floor = paper ? 0.0 : (hyst ? t / c : t) * (1.0 - 1e-9);
    std::vector<npy_intp> ci, cj;
    std::vector<double> cm, cw;
    std::vector<char> ca;
    std::vector<int> per_col;
    std::vector<npy_intp> boost_of_row;  // the boosted column of each row, -1: none
    bool disjoint = true;
    try {
        per_col.assign(static_cast<size_t>(nc), 0);
        if (hyst) {
            boost_of_row.assign(static_cast<size_t>(nr), -1);
            for (npy_intp k = 0; k < nb; ++k) boost_of_row[brow[k]] = bcol[k];
        }
        for (npy_intp i = 0; i < nr; ++i) {
            if (rows[i] < 0) continue;  // all -1: no candidate
            const double* rs = acc.wsum + rows[i] * acc.nc;
            const double* rt = acc.wtot + rows[i] * acc.nc;
            const npy_intp boosted = hyst ? boost_of_row[i] : -1;
            int in_row = 0;
            for (npy_intp j = 0; j < nc; ++j) {
                const double tot = rt[cols[j]];
                if (!(tot > 1e-9)) continue;  // mean -1: never a candidate
                const double sum = rs[cols[j]];
                // mean <= 0 (the sum is not positive) is never a candidate, and neither is a mean
                // clearly below `floor`: skip the division for them
                if (!(sum > 0.0) || (sum < floor * tot && j != boosted)) continue;
                double m = sum / tot;
                m = m < 100.0 ? m : 100.0;  // numpy's minimum (no NaN here: finite sums, tot > 0)
                double w = m;
                if (hyst) {
                    w = m >= 0.0 ? m * c : m;
                    if (j == boosted && m > 0.0) w = (m + h) * c;
                    w = w < 100.0 ? w : 100.0;
                }
                const bool adm = w > 0.0 && w >= t;
                if (!(paper ? w > 0.0 : adm)) continue;
                ci.push_back(i);
                cj.push_back(j);
                cm.push_back(m);
                cw.push_back(w);
                ca.push_back(adm ? 1 : 0);
                if (++in_row > 1 || ++per_col[j] > 1) disjoint = false;
            }
        }
    } catch (const std::bad_alloc&) {
        return PyErr_NoMemory();
    }
    npy_intp k = static_cast<npy_intp>(ci.size());
    PyObject* ai = PyArray_SimpleNew(1, &k, NPY_INTP);
    PyObject* aj = PyArray_SimpleNew(1, &k, NPY_INTP);
    PyObject* am = PyArray_SimpleNew(1, &k, NPY_DOUBLE);
    PyObject* aw = PyArray_SimpleNew(1, &k, NPY_DOUBLE);
    PyObject* aa = PyArray_SimpleNew(1, &k, NPY_BOOL);
    PyObject* out = nullptr;
    if (ai && aj && am && aw && aa) {
        if (k) {
            std::memcpy(PyArray_DATA(reinterpret_cast<PyArrayObject*>(ai)), ci.data(), sizeof(npy_intp) * k);
            std::memcpy(PyArray_DATA(reinterpret_cast<PyArrayObject*>(aj)), cj.data(), sizeof(npy_intp) * k);
            std::memcpy(PyArray_DATA(reinterpret_cast<PyArrayObject*>(am)), cm.data(), sizeof(double) * k);
            std::memcpy(PyArray_DATA(reinterpret_cast<PyArrayObject*>(aw)), cw.data(), sizeof(double) * k);
            std::memcpy(PyArray_DATA(reinterpret_cast<PyArrayObject*>(aa)), ca.data(), sizeof(char) * k);
        }
        out = Py_BuildValue("(OOOOOO)", disjoint ? Py_True : Py_False, ai, aj, am, aw, aa);
    }
    Py_XDECREF(ai);
    Py_XDECREF(aj);
    Py_XDECREF(am);
    Py_XDECREF(aw);
    Py_XDECREF(aa);
    return out;
}

PyMethodDef methods[] = {
    {"fleet_accumulate", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)(void)>(py_fleet_accumulate)),
     METH_FASTCALL,
     "fleet_accumulate(wsum, wtot, rows, cols, scores, old, sign) -> None\n\n"
     "Add one report's non-negative scores and tracked cells to the accumulators at rows x cols\n"
     "(old None: times sign, +1.0 or -1.0), or the difference to its old scores."},
    {"fleet_candidates", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)(void)>(py_fleet_candidates)),
     METH_FASTCALL,
     "fleet_candidates(wsum, wtot, rows, cols, threshold, paper, c, h, boost_rows, boost_cols)\n"
     "    -> (disjoint, i, j, mean, weight, admissible)\n\n"
     "The mean over rows x cols and the candidate pairs of the selection on it (see _arith.cpp)."},
    {nullptr, nullptr, 0, nullptr}};

PyModuleDef moduledef = {PyModuleDef_HEAD_INIT, "_arith",
                         "The selection server's compiled arithmetic (see gazesel/fleet/_arith.cpp).", -1,
                         methods, nullptr, nullptr, nullptr, nullptr};

}  // namespace

PyMODINIT_FUNC PyInit__arith(void) {
    import_array();
    return PyModule_Create(&moduledef);
}
