// The zmpguard closed-loop step written in C++ over Pinocchio: the peer the
// generated C is benchmarked against (zmpguard.bench.peer).
//
// One binary serves every robot: the model is built at run time from a small
// text file written by zmpguard.bench.peer.model_data (joint placements, axes,
// inertias and motor constants of the description), so the compile (minutes,
// header-only Pinocchio) is paid once per toolchain, not once per robot.
//
// Two models of the same tree:
//  * fixed: the stance foot is the world; aba gives q'' for the controller and
//    for the four right-hand sides of the RK4 plant step (v held);
//  * based: the same tree on a planar base PX -> PZ -> RY at the world origin,
//    held at rest (q_b = v_b = a_b = 0). Its base generalised forces are the
//    ground wrench (f_x, f_z, n_y) about the world origin that holds the foot
//    still, so one computeRNEADerivatives gives the wrench, the joint torques
//    and their derivatives with respect to (q, q', q''): r = -n_y / f_z,
//    a = dr/dq'', b = -(dr/dq q' + dr/dq' q''), and
//    v(u) = dtau/dq q' + dtau/dq' q'' + M u + K tau.
// The control law (nominal jerk, predictive or paper switching, min-norm /
// nearest / weighted corrective laws, unloaded-foot and singular fallbacks)
// transcribes zmpguard/codegen/control.py.
// The harness it shares with the 3-D peer (exchange files, the generated library's
// functions, timing, the RK4 step) is peer_harness.hpp.
//
// Usage:
//   peer run  MODEL INPUT OUTPUT           closed loop from INPUT's x0, writes (xp, log)
//   peer time MODEL INPUT REPEATS [LIB]    JSON timings on stdout; LIB: a zmpguard build
//                                          library whose functions are timed the same way
// INPUT (float64, native order): n, N, P, x0[3n], des[4n x N] (column k = step k),
//   params[4n + 7] (KP, KD, KA, w, y_l, y_u, law, switching, dt, gamma, sing_tol),
//   p_gen[P] (the build's packed parameters), probe_xp[3n], probe_des[4n].
// OUTPUT (float64): xp[3n x (N+1)], log[(4n + 6) x N], column-major.

#include "peer_expert.hpp"

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/rnea-derivatives.hpp>

#include "peer_harness.hpp"

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <functional>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

namespace pin = pinocchio;
using Eigen::VectorXd;

namespace {

struct Params {
  VectorXd KP, KD, KA, w;
  double y_l, y_u, law, switching, dt, gamma, sing_tol;
};

struct Link {
  int parent;
  double axis, ox, oz, pitch, mass, cx, cz, iyy, ioff, K;
};

std::vector<Link> read_model(const char* path, double& g) {
  std::ifstream f(path);
  std::string magic;
  int version = 0, nl = 0;
  f >> magic >> version >> nl >> g;
  if (!f || magic != "zmpguard-pinpeer-model" || version != 1 || nl < 2) {
    std::fprintf(stderr, "bad model file %s\n", path);
    std::exit(2);
  }
  std::vector<Link> links(nl);
  for (auto& l : links)
    f >> l.parent >> l.axis >> l.ox >> l.oz >> l.pitch >> l.mass >> l.cx >> l.cz >> l.iyy >> l.ioff >> l.K;
  if (!f) { std::fprintf(stderr, "truncated model file %s\n", path); std::exit(2); }
  return links;
}

pin::Inertia inertia_of(const Link& l) {
  Eigen::Matrix3d I = Eigen::Vector3d(l.ioff, l.iyy, l.ioff).asDiagonal();
  return pin::Inertia(l.mass, Eigen::Vector3d(l.cx, 0.0, l.cz), I);
}

// Joints in description order (parents first), so idx_v of link i is (i - 1) + offset.
void add_tree(pin::Model& m, const std::vector<Link>& links, pin::JointIndex root) {
  std::vector<pin::JointIndex> jid(links.size(), root);
  for (size_t i = 1; i < links.size(); ++i) {
    const Link& l = links[i];
    pin::SE3 place(Eigen::AngleAxisd(l.pitch, Eigen::Vector3d::UnitY()).toRotationMatrix(),
                   Eigen::Vector3d(l.ox, 0.0, l.oz));
    pin::JointIndex parent = jid[l.parent];
    std::string name = "j" + std::to_string(i);
    if (l.axis > 0)
      jid[i] = m.addJoint(parent, pin::JointModelRY(), place, name);
    else
      jid[i] = m.addJoint(parent, pin::JointModelRevoluteUnaligned(0.0, -1.0, 0.0), place, name);
    m.appendBodyToJoint(jid[i], inertia_of(l), pin::SE3::Identity());
  }
}

struct Peer {
  int n;
  pin::Model fm, bm;  // fixed at the foot; on the planar base
  pin::Data fd, bd;
  VectorXd K, qf, vf, af, qdd, u, u_nom, v, rq, rv, a;
  Eigen::MatrixXd Mjj;
  Rk4 rk4;

  explicit Peer(const char* path) {
    double g = 9.81;
    std::vector<Link> links = read_model(path, g);
    n = int(links.size()) - 1;
    add_tree(fm, links, 0);
    pin::JointIndex px = bm.addJoint(0, pin::JointModelPX(), pin::SE3::Identity(), "base_x");
    pin::JointIndex pz = bm.addJoint(px, pin::JointModelPZ(), pin::SE3::Identity(), "base_z");
    pin::JointIndex ry = bm.addJoint(pz, pin::JointModelRY(), pin::SE3::Identity(), "base_ry");
    bm.appendBodyToJoint(ry, inertia_of(links[0]), pin::SE3::Identity());
    add_tree(bm, links, ry);
    fm.gravity.linear(Eigen::Vector3d(0.0, 0.0, -g));
    bm.gravity.linear(Eigen::Vector3d(0.0, 0.0, -g));
    fd = pin::Data(fm);
    bd = pin::Data(bm);
    K.resize(n);
    for (int i = 0; i < n; ++i) K[i] = links[i + 1].K;
    qf = VectorXd::Zero(n + 3); vf = qf; af = qf;
    qdd.resize(n); u.resize(n); u_nom.resize(n); v.resize(n); rq.resize(n); rv.resize(n); a.resize(n);
    Mjj.resize(n, n);
    rk4.resize(3 * n);
  }

  int nlog() const { return 4 * n + 6; }

  // q'' by the articulated-body algorithm on the fixed model.
  template <class Q, class V, class T>
  void forward(const Q& q, const V& qd, const T& tau, VectorXd& out) {
    out = pin::aba(fm, fd, q, qd, tau);
  }

  // r, a, b and the based model's RNEA derivatives (kept in bd) at (q, q', q'').
  template <class Q, class V>
  void zmp_gradients(const Q& q, const V& qd, const VectorXd& qddv, double& r, double& b) {
    qf.tail(n) = q; vf.tail(n) = qd; af.tail(n) = qddv;
    pin::computeRNEADerivatives(bm, bd, qf, vf, af);
    const double fz = bd.tau[1], ny = bd.tau[2];
    r = -ny / fz;
    const double s = -1.0 / (fz * fz);
    rq = s * (bd.dtau_dq.row(2).tail(n).transpose() * fz - ny * bd.dtau_dq.row(1).tail(n).transpose());
    rv = s * (bd.dtau_dv.row(2).tail(n).transpose() * fz - ny * bd.dtau_dv.row(1).tail(n).transpose());
    a = s * (bd.M.row(2).tail(n).transpose() * fz - ny * bd.M.row(1).tail(n).transpose());  // upper part
    b = -(rq.dot(qd) + rv.dot(qddv));
  }

  // One controller step: v (n) and the log (4n + 6) of codegen/control.py.
  void controller(const double* xp, const double* des, const Params& P, double* vout, double* log) {
    Eigen::Map<const VectorXd> q(xp, n), qd(xp + n, n), tau(xp + 2 * n, n);
    Eigen::Map<const VectorXd> q_d(des, n), qd_d(des + n, n), qdd_d(des + 2 * n, n), qddd_d(des + 3 * n, n);
    forward(q, qd, tau, qdd);
    double r, b;
    zmp_gradients(q, qd, qdd, r, b);
    const double fx = bd.tau[0], fz = bd.tau[1];
    u_nom = qddd_d + P.KA.cwiseProduct(qdd_d - qdd) + P.KD.cwiseProduct(qd_d - qd) + P.KP.cwiseProduct(q_d - q);
    const double rdot_nom = a.dot(u_nom) - b;
    const double dt = P.dt;
    const bool predictive = P.switching == 1.0;
    const double y1 = r - P.y_u, y2 = P.y_l - r;
    const double y1dot = rdot_nom, y2dot = -rdot_nom;
    bool act1 = predictive ? (y1 + dt * y1dot >= 0) : (y1 >= 0 && y1dot >= 0);
    bool act2 = predictive ? (y2 + dt * y2dot >= 0) : (y2 >= 0 && y2dot >= 0);
    act2 = act2 && !act1;
    const bool loaded = fz > 0;
    const bool on = P.law > 0;
    const bool enabled = on && loaded;
    act1 = enabled && act1;
    act2 = enabled && act2;
    const double target1 = predictive ? -y1 / dt : -P.gamma * std::max(y1, 0.0);
    const double target2 = predictive ? -y2 / dt : -P.gamma * std::max(y2, 0.0);
    const double c = b + (act1 ? target1 : -target2);
    const bool active = act1 || act2;
    bool singular_cor = false;
    u = u_nom;
    if (active) {
      const bool weighted = P.law == 3.0, min_norm = P.law == 1.0;
      VectorXd d = weighted ? VectorXd(P.w.cwiseProduct(P.w)) : VectorXd::Ones(n);
      VectorXd u0 = min_norm ? VectorXd::Zero(n) : u_nom;
      const double ada = a.dot(d.cwiseProduct(a));
      singular_cor = ada < P.sing_tol;
      if (!singular_cor) u = u0 + d.cwiseProduct(a) * ((c - a.dot(u0)) / ada);
    }
    const bool singular = (active && singular_cor) || (on && !loaded);
    const double mode = singular ? 0.0 : (act1 ? 1.0 : (act2 ? -1.0 : 0.0));
    Mjj = bd.M.bottomRightCorner(n, n).selfadjointView<Eigen::Upper>();
    v = bd.dtau_dq.bottomRightCorner(n, n) * qd + bd.dtau_dv.bottomRightCorner(n, n) * qdd + Mjj * u
        + K.cwiseProduct(bd.tau.tail(n));
    std::memcpy(vout, v.data(), sizeof(double) * n);
    log[0] = r; log[1] = a.dot(u) - b; log[2] = mode; log[3] = singular ? 1.0 : 0.0; log[4] = fz;
    std::memcpy(log + 5, qdd.data(), sizeof(double) * n);
    std::memcpy(log + 5 + n, u.data(), sizeof(double) * n);
    std::memcpy(log + 5 + 2 * n, u_nom.data(), sizeof(double) * n);
    std::memcpy(log + 5 + 3 * n, v.data(), sizeof(double) * n);
    log[5 + 4 * n] = fx;
  }

  // Plant right-hand side (q', q'', v - K tau).
  void rhs(const VectorXd& x, const double* vin, VectorXd& out) {
    Eigen::Map<const VectorXd> vv(vin, n);
    out.head(n) = x.segment(n, n);
    out.segment(n, n) = pin::aba(fm, fd, x.head(n), x.segment(n, n), x.tail(n));
    out.tail(n) = vv - K.cwiseProduct(x.tail(n));
  }

  // One RK4 step of length h with v held.
  void plant_step(const double* xp, const double* vin, double h, double* xnext) {
    rk4.step([this](const VectorXd& x, const double* v, VectorXd& out) { rhs(x, v, out); }, xp, vin, h, xnext);
  }

  void closed_loop(const double* xp, const double* des, const Params& P, double* xnext, double* log, double* vbuf) {
    controller(xp, des, P, vbuf, log);
    plant_step(xp, vbuf, P.dt, xnext);
  }
};

// ------------------------------------------------------------------- the expert peer
// The same controller and closed loop as a Pinocchio expert would write them, on the welded
// model alone (the small joint collection of peer_expert.hpp): zmpg::ExpertDynamics gives q''
// (aba), the ground wrench from aba's forces, M and dw/dq'' (crba) and the rates at q''' = 0 of
// the torques and of the wrench (one O(n) sweep); then r = -n_y / f_z, a = dr/dq'' and
// b = -dr/dt at q''' = 0 by the chain rule, v(u) = v0 + M u, and the plant's first RK4 stage is
// the controller's q''. No heap allocation after construction.
struct ExpertPeer {
  int n;
  zmpg::SmallModel fm;
  zmpg::SmallData pd;  // the plant's
  zmpg::ExpertDynamics dyn;
  VectorXd K, qdd, u, u_nom, v, a, d, u0;
  Rk4 rk4;

  explicit ExpertPeer(const char* path) {
    double g = 9.81;
    std::vector<Link> links = read_model(path, g);
    n = int(links.size()) - 1;
    std::vector<pin::JointIndex> jid(links.size(), 0);
    for (size_t i = 1; i < links.size(); ++i) {
      const Link& l = links[i];
      pin::SE3 place(Eigen::AngleAxisd(l.pitch, Eigen::Vector3d::UnitY()).toRotationMatrix(),
                     Eigen::Vector3d(l.ox, 0.0, l.oz));
      const std::string name = "j" + std::to_string(i);
      if (l.axis > 0) jid[i] = fm.addJoint(jid[l.parent], pin::JointModelRevoluteTpl<double, 0, 1>(), place, name);
      else jid[i] = fm.addJoint(jid[l.parent], pin::JointModelRevoluteUnalignedTpl<double, 0>(0.0, -1.0, 0.0), place, name);
      fm.appendBodyToJoint(jid[i], inertia_of(l), pin::SE3::Identity());
    }
    fm.gravity.linear(Eigen::Vector3d(0.0, 0.0, -g));
    pd = zmpg::SmallData(fm);
    dyn.init(fm, inertia_of(links[0]));
    K.resize(n);
    for (int i = 0; i < n; ++i) K[i] = links[i + 1].K;
    for (VectorXd* x : {&qdd, &u, &u_nom, &v, &a, &d, &u0}) x->resize(n);
    rk4.resize(3 * n);
  }

  int nlog() const { return 4 * n + 6; }

  // One controller step: v (n) and the log (4n + 6) of codegen/control.py.
  void controller(const double* xp, const double* des, const Params& P, double* vout, double* log) {
    Eigen::Map<const VectorXd> q(xp, n), qd(xp + n, n), tau(xp + 2 * n, n);
    Eigen::Map<const VectorXd> q_d(des, n), qd_d(des + n, n), qdd_d(des + 2 * n, n), qddd_d(des + 3 * n, n);
    dyn.run(fm, q, qd, tau);
    qdd = dyn.fd.ddq;
    const double fx = dyn.w.linear()[0], fz = dyn.w.linear()[2], ny = dyn.w.angular()[1];
    const double r = -ny / fz, s = -1.0 / (fz * fz);
    a = s * (dyn.Gw.row(4).transpose() * fz - ny * dyn.Gw.row(2).transpose());
    const double b = -s * (dyn.wdot.angular()[1] * fz - ny * dyn.wdot.linear()[2]);
    u_nom = qddd_d + P.KA.cwiseProduct(qdd_d - qdd) + P.KD.cwiseProduct(qd_d - qd) + P.KP.cwiseProduct(q_d - q);
    const double rdot_nom = a.dot(u_nom) - b;
    const double dt = P.dt;
    const bool predictive = P.switching == 1.0;
    const double y1 = r - P.y_u, y2 = P.y_l - r;
    bool act1 = predictive ? (y1 + dt * rdot_nom >= 0) : (y1 >= 0 && rdot_nom >= 0);
    bool act2 = predictive ? (y2 - dt * rdot_nom >= 0) : (y2 >= 0 && -rdot_nom >= 0);
    act2 = act2 && !act1;
    const bool loaded = fz > 0, on = P.law > 0;
    act1 = on && loaded && act1;
    act2 = on && loaded && act2;
    const double target1 = predictive ? -y1 / dt : -P.gamma * std::max(y1, 0.0);
    const double target2 = predictive ? -y2 / dt : -P.gamma * std::max(y2, 0.0);
    const double c = b + (act1 ? target1 : -target2);
    const bool active = act1 || act2;
    bool singular_cor = false;
    u = u_nom;
    if (active) {
      const bool weighted = P.law == 3.0, min_norm = P.law == 1.0;
      if (weighted) d = P.w.cwiseProduct(P.w); else d.setOnes();
      if (min_norm) u0.setZero(); else u0 = u_nom;
      const double ada = a.dot(d.cwiseProduct(a));
      singular_cor = ada < P.sing_tol;
      if (!singular_cor) u = u0 + d.cwiseProduct(a) * ((c - a.dot(u0)) / ada);
    }
    const bool singular = (active && singular_cor) || (on && !loaded);
    const double mode = singular ? 0.0 : (act1 ? 1.0 : (act2 ? -1.0 : 0.0));
    v = dyn.tdot + K.cwiseProduct(tau);
    v.noalias() += dyn.M * u;
    std::memcpy(vout, v.data(), sizeof(double) * n);
    log[0] = r; log[1] = a.dot(u) - b; log[2] = mode; log[3] = singular ? 1.0 : 0.0; log[4] = fz;
    std::memcpy(log + 5, qdd.data(), sizeof(double) * n);
    std::memcpy(log + 5 + n, u.data(), sizeof(double) * n);
    std::memcpy(log + 5 + 2 * n, u_nom.data(), sizeof(double) * n);
    std::memcpy(log + 5 + 3 * n, v.data(), sizeof(double) * n);
    log[5 + 4 * n] = fx;
  }

  // Plant right-hand side (q', q'', v - K tau).
  void rhs(const VectorXd& x, const double* vin, VectorXd& out) {
    Eigen::Map<const VectorXd> vv(vin, n);
    out.head(n) = x.segment(n, n);
    out.segment(n, n) = pin::aba(fm, pd, x.head(n), x.segment(n, n), x.tail(n));
    out.tail(n) = vv - K.cwiseProduct(x.tail(n));
  }

  void plant_step(const double* xp, const double* vin, double h, double* xnext) {
    rk4.step([this](const VectorXd& x, const double* vv, VectorXd& out) { rhs(x, vv, out); }, xp, vin, h, xnext);
  }

  // The controller, then the plant from its own q'' (the first RK4 stage needs no aba).
  void closed_loop(const double* xp, const double* des, const Params& P, double* xnext, double* log, double* vbuf) {
    controller(xp, des, P, vbuf, log);
    Eigen::Map<const VectorXd> qd(xp + n, n), tau(xp + 2 * n, n), vv(vbuf, n);
    rk4.k1.head(n) = qd; rk4.k1.segment(n, n) = qdd; rk4.k1.tail(n) = vv - K.cwiseProduct(tau);
    rk4.from_k1([this](const VectorXd& x, const double* w, VectorXd& out) { rhs(x, w, out); }, xp, vbuf, P.dt, xnext);
  }
};

struct Input {
  int n = 0;
  long N = 0, P = 0;
  std::vector<double> x0, des, gen_p, probe_xp, probe_des;
  Params prm;
};

Input read_input(const char* path) {
  const std::vector<double> buf = read_doubles(path, 3);
  Input in;
  in.n = int(buf[0]); in.N = long(buf[1]); in.P = long(buf[2]);
  const int n = in.n;
  const size_t need = 3 + 3 * n + 4 * n * in.N + (4 * n + 7) + in.P + 3 * n + 4 * n;
  check_count(path, buf.size(), need);
  const double* p = buf.data() + 3;
  in.x0.assign(p, p + 3 * n); p += 3 * n;
  in.des.assign(p, p + 4 * n * in.N); p += 4 * n * in.N;
  in.prm.KP = Eigen::Map<const VectorXd>(p, n); p += n;
  in.prm.KD = Eigen::Map<const VectorXd>(p, n); p += n;
  in.prm.KA = Eigen::Map<const VectorXd>(p, n); p += n;
  in.prm.w = Eigen::Map<const VectorXd>(p, n); p += n;
  in.prm.y_l = *p++; in.prm.y_u = *p++; in.prm.law = *p++; in.prm.switching = *p++;
  in.prm.dt = *p++; in.prm.gamma = *p++; in.prm.sing_tol = *p++;
  in.gen_p.assign(p, p + in.P); p += in.P;
  in.probe_xp.assign(p, p + 3 * n); p += 3 * n;
  in.probe_des.assign(p, p + 4 * n);
  return in;
}

// Median-ready samples: seconds per call of fn, over `repeats` batches of `calls`.
template <class F>
std::vector<double> sample(F&& fn, long calls, int repeats) {
  for (long i = 0; i < std::max(1L, calls / 10); ++i) fn();
  std::vector<double> out;
  for (int r = 0; r < repeats; ++r) {
    const double t0 = now();
    for (long i = 0; i < calls; ++i) fn();
    out.push_back((now() - t0) / double(calls));
  }
  return out;
}

template <class P>
int run_with(P& peer, const Input& in, const char* output) {
  if (check_n(in.n, peer.n)) return 2;
  const int n = in.n, nl = peer.nlog();
  std::vector<double> X(size_t(3 * n) * (in.N + 1)), L(size_t(nl) * in.N), vb(n);
  std::copy(in.x0.begin(), in.x0.end(), X.begin());
  for (long k = 0; k < in.N; ++k)
    peer.closed_loop(&X[3 * n * k], &in.des[4 * n * k], in.prm, &X[3 * n * (k + 1)], &L[nl * k], vb.data());
  return write_doubles(output, {&X, &L});
}

int cmd_run(const char* model, const char* input, const char* output, bool expert) {
  Input in = read_input(input);
  if (expert) {
    ExpertPeer peer(model);
    return run_with(peer, in, output);
  }
  Peer peer(model);
  return run_with(peer, in, output);
}

int cmd_time(const char* model, const char* input, int repeats, const char* libpath) {
  Peer peer(model);
  ExpertPeer expert(model);
  Input in = read_input(input);
  if (check_n(in.n, peer.n)) return 2;
  const int n = in.n, nl = peer.nlog();
  const long N = in.N;
  std::vector<double> X(size_t(3 * n) * (N + 1)), L(size_t(nl) * N), vb(n);
  auto peer_loop = [&]() {
    std::copy(in.x0.begin(), in.x0.end(), X.begin());
    for (long k = 0; k < N; ++k)
      peer.closed_loop(&X[3 * n * k], &in.des[4 * n * k], in.prm, &X[3 * n * (k + 1)], &L[nl * k], vb.data());
    escape(X);
  };
  void* lib = nullptr;
  GenFun gcl;
  std::vector<double> GX(size_t(3 * n) * (N + 1)), GL;
  if (libpath) {
    lib = open_library(libpath);
    if (!lib) return 2;
    if (!gcl.load(lib, "closed_loop")) { std::fprintf(stderr, "no closed_loop in %s\n", libpath); return 2; }
  }
  // the generated log may have another length: size it from the function's output sparsity
  typedef const casadi_int* (*csp_t)(casadi_int);
  long glog = nl;
  if (lib) {
    csp_t sp = reinterpret_cast<csp_t>(dlsym(lib, "closed_loop_sparsity_out"));
    if (sp) glog = long(sp(1)[0]);
  }
  GL.resize(size_t(glog) * N);
  auto expert_loop = [&]() {
    std::copy(in.x0.begin(), in.x0.end(), X.begin());
    for (long k = 0; k < N; ++k)
      expert.closed_loop(&X[3 * n * k], &in.des[4 * n * k], in.prm, &X[3 * n * (k + 1)], &L[nl * k], vb.data());
    escape(X);
  };
  std::vector<std::function<void()>> loops = {peer_loop, expert_loop};
  if (lib) loops.push_back([&]() { gen_closed_loop(gcl, in.x0, in.des, in.gen_p, n, N, glog, GX, GL); });
  std::vector<std::vector<double>> T;
  time_interleaved(loops, repeats, N, T);
  const std::vector<double>& tp = T[0];
  const std::vector<double> tg = lib ? T[2] : std::vector<double>();
  // Primitives at the probe state.
  const double* xp = in.probe_xp.data();
  Eigen::Map<const VectorXd> q(xp, n), qd(xp + n, n), tau(xp + 2 * n, n);
  VectorXd qddp = pin::aba(peer.fm, peer.fd, q, qd, tau);
  VectorXd out(n);
  double r = 0, b = 0;
  std::vector<double> lg(nl), xn(3 * n);
  // calls per batch: about 20 ms of the closed-loop step
  const double step_s = tp.empty() ? 1e-5 : *std::min_element(tp.begin(), tp.end());
  auto calls_for = [&](double rel) { return std::max(200L, long(0.02 / (step_s * rel))); };
  struct Row { std::string name; std::vector<double> s; };
  std::vector<Row> prim;
  prim.push_back({"aba", sample([&] { out = pin::aba(peer.fm, peer.fd, q, qd, tau); escape(out); }, calls_for(0.2), repeats)});
  prim.push_back({"rnea", sample([&] { out = pin::rnea(peer.fm, peer.fd, q, qd, qddp); escape(out); }, calls_for(0.1), repeats)});
  prim.push_back({"crba", sample([&] { pin::crba(peer.fm, peer.fd, q); escape(peer.fd.M); }, calls_for(0.1), repeats)});
  prim.push_back({"computeRNEADerivatives", sample([&] {
    peer.qf.tail(n) = q; peer.vf.tail(n) = qd; peer.af.tail(n) = qddp;
    pin::computeRNEADerivatives(peer.bm, peer.bd, peer.qf, peer.vf, peer.af); escape(peer.bd.dtau_dq); }, calls_for(0.4), repeats)});
  prim.push_back({"zmp_and_gradients", sample([&] { peer.zmp_gradients(q, qd, qddp, r, b); escape(r); escape(b); }, calls_for(0.4), repeats)});
  prim.push_back({"controller", sample([&] { peer.controller(xp, in.probe_des.data(), in.prm, vb.data(), lg.data()); escape(lg); }, calls_for(0.5), repeats)});
  prim.push_back({"plant_step", sample([&] { peer.plant_step(xp, vb.data(), in.prm.dt, xn.data()); escape(xn); }, calls_for(0.6), repeats)});
  std::vector<Row> eprim;
  eprim.push_back({"dynamics", sample([&] { expert.dyn.run(expert.fm, q, qd, tau); escape(expert.dyn.tdot); }, calls_for(0.3), repeats)});
  eprim.push_back({"controller", sample([&] { expert.controller(xp, in.probe_des.data(), in.prm, vb.data(), lg.data()); escape(lg); }, calls_for(0.4), repeats)});
  eprim.push_back({"plant_step", sample([&] { expert.plant_step(xp, vb.data(), in.prm.dt, xn.data()); escape(xn); }, calls_for(0.6), repeats)});
  std::vector<Row> gprim;
  if (lib) {
    // generated functions at the same probe state, each with its own buffers
    std::vector<double> zq(xp, xp + n), zqd(xp + n, xp + 2 * n), ztau(xp + 2 * n, xp + 3 * n);
    std::vector<double> zqdd(qddp.data(), qddp.data() + n), zu(n, 0.0), o1(size_t(n) * n + 8), o2(8), o3(glog + 8);
    struct G { const char* name; std::vector<const double*> in; int nout; double rel; };
    std::vector<G> gs = {
        {"forward_dynamics", {zq.data(), zqd.data(), ztau.data()}, 1, 0.2},
        {"inverse_dynamics", {zq.data(), zqd.data(), zqdd.data()}, 1, 0.1},
        {"mass_matrix", {zq.data()}, 1, 0.1},
        {"ground_wrench", {zq.data(), zqd.data(), zqdd.data()}, 1, 0.1},
        {"zmp", {zq.data(), zqd.data(), zqdd.data()}, 1, 0.1},
        {"zmp_gradients", {zq.data(), zqd.data(), zqdd.data()}, 2, 0.2},
        {"v_of_u", {zq.data(), zqd.data(), zqdd.data(), zu.data()}, 1, 0.2},
        {"controller", {xp, in.probe_des.data(), in.gen_p.data()}, 3, 0.3},
        {"plant_step", {xp, zu.data(), &in.prm.dt}, 1, 0.6},
        {"closed_loop", {xp, in.probe_des.data(), in.gen_p.data()}, 2, 1.0},
    };
    std::vector<double> big(size_t(3 * n) + size_t(glog) + size_t(n) * n + 64);
    for (auto& g : gs) {
      GenFun fn;
      if (!fn.load(lib, g.name)) continue;
      for (size_t i = 0; i < g.in.size() && i < fn.arg.size(); ++i) fn.arg[i] = g.in[i];
      // outputs: disjoint slices of one buffer large enough for any of them
      double* base = big.data();
      fn.res[0] = base;
      if (g.nout > 1) fn.res[1] = base + size_t(n) * n + 8;
      if (g.nout > 2) fn.res[2] = base + size_t(n) * n + 8 + 3 * n + 8;
      if (big.size() < size_t(n) * n + 16 + 3 * n + 8 + glog + 8) big.resize(size_t(n) * n + 16 + 3 * n + glog + 64);
      gprim.push_back({g.name, sample([&] { fn.call(); escape(big); }, calls_for(g.rel), repeats)});
    }
  }
  std::ostringstream js;
  js << "{\"n\": " << n << ", \"steps\": " << N << ", \"repeats\": " << repeats
     << closed_loop_json(tp, tg, lib != nullptr) << ", \"expert_closed_loop_step_us\": " << json_list(T[1], 1e6);
  js << ", \"primitives_us\": {";
  for (size_t i = 0; i < prim.size(); ++i) js << (i ? ", " : "") << "\"" << prim[i].name << "\": " << json_list(prim[i].s, 1e6);
  js << "}, \"expert_primitives_us\": {";
  for (size_t i = 0; i < eprim.size(); ++i) js << (i ? ", " : "") << "\"" << eprim[i].name << "\": " << json_list(eprim[i].s, 1e6);
  js << "}";
  if (lib) {
    js << ", \"generated_primitives_us\": {";
    for (size_t i = 0; i < gprim.size(); ++i) js << (i ? ", " : "") << "\"" << gprim[i].name << "\": " << json_list(gprim[i].s, 1e6);
    js << "}";
  }
  js << "}";
  std::cout << js.str() << std::endl;
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc >= 5 && std::strcmp(argv[1], "run") == 0)
    return cmd_run(argv[2], argv[3], argv[4], argc >= 6 && std::strcmp(argv[5], "expert") == 0);
  if (argc >= 5 && std::strcmp(argv[1], "time") == 0)
    return cmd_time(argv[2], argv[3], std::atoi(argv[4]), argc >= 6 ? argv[5] : nullptr);
  std::fprintf(stderr, "usage: %s run MODEL INPUT OUTPUT [expert] | time MODEL INPUT REPEATS [LIB]\n", argv[0]);
  return 2;
}
