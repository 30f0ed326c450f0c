// The harness both C++/Pinocchio peers share (pinocchio_peer.cpp, planar;
// pinocchio_peer3d.cpp, 3-D): the exchange files, the loader of a build's
// generated functions, the clock and the JSON lists of the timings, the RK4
// plant step and the closed loop of the generated library timed against the
// peer's, interleaved.
//
// Each peer includes it once, after the Pinocchio headers (it uses Eigen and
// PINOCCHIO_VERSION). Everything here has internal linkage, as it had in each
// peer's own source, so the compiler sees and inlines it as before.
// zmpguard.bench.peer writes this header next to the peer's source when it
// compiles one, and its text is part of the peer's cache key.

#ifndef ZMPGUARD_PEER_HARNESS_HPP
#define ZMPGUARD_PEER_HARNESS_HPP

#include <Eigen/Core>

#include <dlfcn.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <functional>
#include <initializer_list>
#include <sstream>
#include <string>
#include <vector>

namespace {

// Keeps the optimiser from dropping a timed computation whose result is unused.
template <class T>
inline void escape(T const& v) { asm volatile("" : : "g"(&v) : "memory"); }

// ------------------------------------------------------------ exchange files
// The float64 values of an input file (native order); at least `head` of them
// (the header counts), else the peer stops with exit code 2.
std::vector<double> read_doubles(const char* path, size_t head) {
  std::ifstream f(path, std::ios::binary);
  f.seekg(0, std::ios::end);
  const long bytes = long(f.tellg());
  f.seekg(0);
  std::vector<double> buf(bytes / sizeof(double));
  f.read(reinterpret_cast<char*>(buf.data()), long(buf.size() * sizeof(double)));
  if (buf.size() < head) { std::fprintf(stderr, "bad input %s\n", path); std::exit(2); }
  return buf;
}

// Stops with exit code 2 unless the input holds exactly the `need` values its header promises.
void check_count(const char* path, size_t have, size_t need) {
  if (have != need) {
    std::fprintf(stderr, "input %s has %zu values, expected %zu\n", path, have, need);
    std::exit(2);
  }
}

// Writes the arrays one after the other as float64: 0 when written, else 3 (the peer's exit code).
int write_doubles(const char* path, std::initializer_list<const std::vector<double>*> arrays) {
  std::ofstream f(path, std::ios::binary);
  for (const std::vector<double>* a : arrays)
    f.write(reinterpret_cast<const char*>(a->data()), long(a->size() * sizeof(double)));
  return f ? 0 : 3;
}

// 0 when the input's n is the model's, else 2 with a message (the peer's exit code).
int check_n(int input_n, int model_n) {
  if (input_n != model_n) { std::fprintf(stderr, "input n = %d, model n = %d\n", input_n, model_n); return 2; }
  return 0;
}

// ------------------------------------------------------------ generated library
typedef long long casadi_int;
typedef int (*cfun_t)(const double**, double**, casadi_int*, double*, int);
typedef int (*cwork_t)(casadi_int*, casadi_int*, casadi_int*, casadi_int*);

// One CasADi-generated function of a build's library with its argument, result and work buffers.
struct GenFun {
  cfun_t f = nullptr;
  std::vector<const double*> arg;
  std::vector<double*> res;
  std::vector<casadi_int> iw;
  std::vector<double> w;
  bool load(void* lib, const std::string& name) {
    f = reinterpret_cast<cfun_t>(dlsym(lib, name.c_str()));
    cwork_t wk = reinterpret_cast<cwork_t>(dlsym(lib, (name + "_work").c_str()));
    if (!f || !wk) return false;
    casadi_int sa = 0, sr = 0, si = 0, sw = 0;
    wk(&sa, &sr, &si, &sw);
    arg.assign(size_t(sa) + 1, nullptr); res.assign(size_t(sr) + 1, nullptr);
    iw.assign(size_t(si) + 1, 0); w.assign(size_t(sw) + 1, 0.0);
    return true;
  }
  int call() { return f(arg.data(), res.data(), iw.data(), w.data(), 0); }
};

// The build's shared library, or nullptr after a message saying why not.
void* open_library(const char* path) {
  void* lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
  if (!lib) std::fprintf(stderr, "dlopen %s: %s\n", path, dlerror());
  return lib;
}

// The generated closed_loop over N steps from x0: states into X (3n x N+1), logs into L (nlog a step).
void gen_closed_loop(GenFun& g, const std::vector<double>& x0, const std::vector<double>& des,
                     const std::vector<double>& gen_p, int n, long N, long nlog, std::vector<double>& X,
                     std::vector<double>& L) {
  std::copy(x0.begin(), x0.end(), X.begin());
  g.arg[2] = gen_p.data();
  for (long k = 0; k < N; ++k) {
    g.arg[0] = &X[3 * n * k]; g.arg[1] = &des[4 * n * k];
    g.res[0] = &X[3 * n * (k + 1)]; g.res[1] = &L[nlog * k];
    g.call();
  }
  escape(X);
}

// ------------------------------------------------------------ timing
// Seconds on a monotonic clock.
double now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// The closed loops timed in A/B pairs, interleaved so that drift of the machine's speed hits
// both: seconds per step of the peer's loop into tp and, with `gen`, of the generated one into tg.
template <class PeerLoop, class GenLoop>
void time_closed_loops(PeerLoop&& peer_loop, GenLoop&& gen_loop, bool gen, int repeats, long N,
                       std::vector<double>& tp, std::vector<double>& tg) {
  peer_loop();
  if (gen) gen_loop();
  for (int r = 0; r < repeats; ++r) {
    double t0 = now();
    peer_loop();
    tp.push_back((now() - t0) / double(N));
    if (gen) {
      t0 = now();
      gen_loop();
      tg.push_back((now() - t0) / double(N));
    }
  }
}

// Several closed loops of N steps each, timed in turn within every repeat (so drift of the
// machine's speed hits all alike): T[k] holds loop k's seconds per step, one entry a repeat.
inline void time_interleaved(const std::vector<std::function<void()>>& loops, int repeats, long N,
                             std::vector<std::vector<double>>& T) {
  T.assign(loops.size(), {});
  for (const auto& f : loops) f();
  for (int r = 0; r < repeats; ++r)
    for (size_t k = 0; k < loops.size(); ++k) {
      const double t0 = now();
      loops[k]();
      T[k].push_back((now() - t0) / double(N));
    }
}

// Per-call seconds of the controllers `ctrl` and plant steps `plant` at one state, each timed
// over `calls` calls in turn within every repeat (after a warm-up): C[k], Pl[k].
inline void time_calls(const std::vector<std::function<void()>>& ctrl, const std::vector<std::function<void()>>& plant,
                       int repeats, long calls, std::vector<std::vector<double>>& C,
                       std::vector<std::vector<double>>& Pl) {
  C.assign(ctrl.size(), {});
  Pl.assign(plant.size(), {});
  for (long i = 0; i < calls / 10; ++i)
    for (const auto& f : ctrl) f();
  auto batch = [&](const std::function<void()>& f) {
    const double t0 = now();
    for (long i = 0; i < calls; ++i) f();
    return (now() - t0) / double(calls);
  };
  for (int r = 0; r < repeats; ++r) {
    for (size_t k = 0; k < ctrl.size(); ++k) C[k].push_back(batch(ctrl[k]));
    for (size_t k = 0; k < plant.size(); ++k) Pl[k].push_back(batch(plant[k]));
  }
}

// A JSON list of v scaled by `scale` (9 significant digits).
std::string json_list(const std::vector<double>& v, double scale) {
  std::ostringstream s;
  s.precision(9);
  s << "[";
  for (size_t i = 0; i < v.size(); ++i) s << (i ? ", " : "") << v[i] * scale;
  s << "]";
  return s.str();
}

// The JSON entries after the run's counts: the Eigen and Pinocchio versions and the closed-loop
// steps of the peer and (with `gen`) of the generated library, us.
std::string closed_loop_json(const std::vector<double>& tp, const std::vector<double>& tg, bool gen) {
  std::ostringstream js;
  js << ", \"eigen\": \"" << EIGEN_WORLD_VERSION << "." << EIGEN_MAJOR_VERSION << "." << EIGEN_MINOR_VERSION << "\""
     << ", \"pinocchio\": \"" << PINOCCHIO_VERSION << "\""
     << ", \"closed_loop_step_us\": " << json_list(tp, 1e6);
  if (gen) js << ", \"generated_closed_loop_step_us\": " << json_list(tg, 1e6);
  return js.str();
}

// ------------------------------------------------------------ the plant
// The work vectors of one RK4 step of the plant x = (q, q', tau) with v held.
struct Rk4 {
  Eigen::VectorXd k1, k2, k3, k4, xt;

  void resize(int size) { k1.resize(size); k2 = k1; k3 = k1; k4 = k1; xt = k1; }

  // One step of length h from xp into xnext; rhs(x, v, out) is the plant's right-hand side.
  template <class Rhs>
  void step(Rhs&& rhs, const double* xp, const double* vin, double h, double* xnext) {
    Eigen::Map<const Eigen::VectorXd> x(xp, xt.size());
    xt = x;
    rhs(xt, vin, k1);
    from_k1(rhs, xp, vin, h, xnext);
  }

  // The same step with the first stage k1 already set (e.g. from the controller's own q'').
  template <class Rhs>
  void from_k1(Rhs&& rhs, const double* xp, const double* vin, double h, double* xnext) {
    Eigen::Map<const Eigen::VectorXd> x(xp, xt.size());
    xt = x + (h / 2) * k1; rhs(xt, vin, k2);
    xt = x + (h / 2) * k2; rhs(xt, vin, k3);
    xt = x + h * k3; rhs(xt, vin, k4);
    Eigen::Map<Eigen::VectorXd>(xnext, xt.size()) = x + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4);
  }
};

}  // namespace

#endif  // ZMPGUARD_PEER_HARNESS_HPP
