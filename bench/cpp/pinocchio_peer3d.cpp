// The zmpguard 3-D (spatial) controller and closed-loop step written in C++ over
// Pinocchio: the peer the generated C of a spatial build is benchmarked against
// (zmpguard.bench.peer3d).
//
// One binary serves every spatial robot: the model is built at run time from a
// text file written by zmpguard.bench.peer3d.model_data (the description's joint
// origins, rpy, axes, inertias and motor constants), so the compile is paid
// once per toolchain. Pinocchio's algorithms are instantiated over a joint
// collection of the joint types used here (revolute about x, y, z or an
// arbitrary axis, prismatic along x, y, z, and the mimic joint
// Pinocchio's model code requires), which keeps the header-only compile near a
// minute instead of many. A joint about +-x, +-y, +-z uses Pinocchio's revolute
// joint about that axis, as its URDF parser would.
//
// Two models of the same tree, both rooted at the stance sole:
//  * fixed: the sole is welded to the world (the plant zmpguard integrates);
//    aba gives q'' for the controller and for the four RK4 right-hand sides;
//  * based: the same tree on six base joints PX, PY, PZ, RX, RY, RZ at the
//    world origin, held at rest (q_b = v_b = a_b = 0). At rest the base frames
//    coincide with the world, so the base generalised forces are the ground
//    wrench (f_x, f_y, f_z, n_x, n_y, n_z) about the sole origin that holds the
//    sole still; one computeRNEADerivatives gives the wrench, the joint torques,
//    their derivatives with respect to (q, q', q'') and M.
// From these, by the chain rule: p = (-n_y/f_z, n_x/f_z), the yaw moment about
// the ZMP n_z' = n_z - p_x f_y + p_y f_x, the rates y' = G u + kappa of
// y = (p, f_x, f_y, f_z, n_z') (G = dy/dq'', kappa = dy/dq q' + dy/dq' q''), and
// v(u) = dtau/dq q' + dtau/dq' q'' + M u + K tau.
// The controller (nominal jerk; one QP row per polygon edge, contact, the
// friction pyramid, the yaw moment, the joint box, the motor rows; predictive
// or paper switching; the scaled least-distance QP solved by the dual
// active-set method of Goldfarb and Idnani with the same slots, tolerances and
// relaxation phases; the log) transcribes zmpguard/codegen/control_spatial.py
// and zmpguard/codegen/qp.py.
// The harness it shares with the planar peer (exchange files, the generated library's
// functions, timing, the RK4 step) is peer_harness.hpp.
//
// Usage:
//   peer3d run   MODEL INPUT OUTPUT          closed loop from INPUT's x0: xp (3n x N+1), log (nlog x N)
//   peer3d steps MODEL INPUT OUTPUT          per probe: v, u, log, plant step (3n) with that v
//   peer3d time  MODEL INPUT REPEATS [LIB]   JSON timings on stdout; LIB: a spatial build's library
// INPUT (float64): n, N, P, V, n_probe, K, max_iter, x0[3n], des[4n x N], prm[9n + 3V + 24],
//   p_gen[P], probes[n_probe x (3n + 4n)].

#include "peer_expert.hpp"

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/rnea-derivatives.hpp>

#include "peer_harness.hpp"

#include <algorithm>
#include <cmath>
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
using Eigen::MatrixXd;
using Eigen::VectorXd;
typedef zmpg::SmallModel Model;
typedef zmpg::SmallData Data;
typedef pin::JointModelRevoluteUnalignedTpl<double, 0> Revolute;

namespace {

struct Link {
  int parent;
  double axis[3], origin[3], rpy[3], mass, com[3], inertia[6], K;
};

std::vector<Link> read_model(const char* path, double& g) {
  std::ifstream f(path);
  std::string magic;
  int version = 0, nl = 0;
  f >> magic >> version >> nl >> g;
  if (!f || magic != "zmpguard-pinpeer3d-model" || version != 1 || nl < 2) {
    std::fprintf(stderr, "bad model file %s\n", path);
    std::exit(2);
  }
  std::vector<Link> links(nl);
  for (auto& l : links) {
    f >> l.parent;
    for (double& x : l.axis) f >> x;
    for (double& x : l.origin) f >> x;
    for (double& x : l.rpy) f >> x;
    f >> l.mass;
    for (double& x : l.com) f >> x;
    for (double& x : l.inertia) f >> x;
    f >> l.K;
  }
  if (!f) { std::fprintf(stderr, "truncated model file %s\n", path); std::exit(2); }
  return links;
}

pin::Inertia inertia_of(const Link& l) {
  const double* I = l.inertia;  // ixx, ixy, ixz, iyy, iyz, izz about the CoM, link axes
  Eigen::Matrix3d J;
  J << I[0], I[1], I[2], I[1], I[3], I[4], I[2], I[4], I[5];
  return pin::Inertia(l.mass, Eigen::Vector3d(l.com[0], l.com[1], l.com[2]), J);
}

// URDF rpy: R = Rz(yaw) Ry(pitch) Rx(roll)
Eigen::Matrix3d rpy_matrix(const double* rpy) {
  return (Eigen::AngleAxisd(rpy[2], Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(rpy[1], Eigen::Vector3d::UnitY())
          * Eigen::AngleAxisd(rpy[0], Eigen::Vector3d::UnitX())).toRotationMatrix();
}

// The joints in description order (parents first): idx_v of link i is (i - 1) + offset.
// A joint about +-x, +-y or +-z is Pinocchio's revolute joint about that axis (as its URDF
// parser makes it), any other axis the unaligned one; sign[i - 1] = -1 where the axis is
// negative (Pinocchio's coordinate is then -q), so q_pin = sign . q, tau_pin = sign . tau.
void add_tree(Model& m, const std::vector<Link>& links, pin::JointIndex root, VectorXd& sign) {
  std::vector<pin::JointIndex> jid(links.size(), root);
  sign = VectorXd::Ones(int(links.size()) - 1);
  for (size_t i = 1; i < links.size(); ++i) {
    const Link& l = links[i];
    pin::SE3 place(rpy_matrix(l.rpy), Eigen::Vector3d(l.origin[0], l.origin[1], l.origin[2]));
    Eigen::Vector3d ax(l.axis[0], l.axis[1], l.axis[2]);
    ax.normalize();
    int k = -1;
    for (int c = 0; c < 3; ++c)
      if (std::fabs(ax[c]) == 1.0 && ax[(c + 1) % 3] == 0.0 && ax[(c + 2) % 3] == 0.0) k = c;
    const std::string name = "j" + std::to_string(i);
    const pin::JointIndex parent = jid[l.parent];
    if (k == 0) jid[i] = m.addJoint(parent, pin::JointModelRevoluteTpl<double, 0, 0>(), place, name);
    else if (k == 1) jid[i] = m.addJoint(parent, pin::JointModelRevoluteTpl<double, 0, 1>(), place, name);
    else if (k == 2) jid[i] = m.addJoint(parent, pin::JointModelRevoluteTpl<double, 0, 2>(), place, name);
    else jid[i] = m.addJoint(parent, Revolute(ax), place, name);
    if (k >= 0) sign[int(i) - 1] = ax[k];
    m.appendBodyToJoint(jid[i], inertia_of(l), pin::SE3::Identity());
  }
}

// The controller's parameters (the build's, picked by name in zmpguard.bench.peer3d.peer_params)
struct Params {
  VectorXd KP, KD, KA, w, q_lo, q_hi, qd_max, tau_max, v_max, edge_d;
  MatrixXd edge_n;  // 2 x V
  double law, switching, dt, gamma, sing_tol, f_min, mu, lam_q, lam_v, mu_yaw;
  bool en_contact, en_friction, en_position, en_velocity, en_torque, en_input;
  double BIG, TOL_V, TOL_D, TOL_A, TOL_R, soft[4];
};

// ------------------------------------------------------------------- the QP
// min 1/2 |z|^2 + 1/2 sum s_i^2 / soft_i  s.t.  lo_i - s_i <= g_i^T z <= hi_i + s_i, the sides
// s < m (g_i^T z <= hi_i) and m + i (-g_i^T z <= -lo_i); K slots for the active set.
struct QP {
  int n = 0, m = 0, K = 0, max_iter = 0;
  const Params* P = nullptr;
  // data
  MatrixXd G;  // m x n
  VectorXd hi, lo, soft;
  // state
  VectorXd z, lam, sft, w, r, y, dz, gz;
  MatrixXd N, Q, L;  // N: K x n
  std::vector<int> occ, sid, inset;
  int p = -1, steps = 0;
  double lam_p = 0;
  bool adding = false, done = false, infeasible = false, iter_limit = false;
  // the expert peer's solver (lean): the same iterates, at a cost in what is in use. The pick
  // scans the sides of the rows with a bound (live_sides, set with the rows; a side whose bound
  // is BIG is never violated), a step factors and updates only the slots below hw (one past the
  // highest occupied slot; the others are free and add exact zeros), no heap allocation.
  bool lean = false;
  int hw = 0;
  std::vector<int> live_rows, live_sides;
  VectorXd gp;

  void init(int n_, int m_, int K_, int it_, const Params* P_) {
    n = n_; m = m_; K = K_; max_iter = it_; P = P_;
    G.resize(m, n); hi.resize(m); lo.resize(m); soft.resize(m);
    z.resize(n); lam.resize(K); sft.resize(K); w.resize(K); r.resize(K); y.resize(K); dz.resize(n); gz.resize(m);
    N.resize(K, n); Q.resize(K, K); L.resize(K, K);
    occ.resize(K); sid.resize(K); inset.resize(2 * m);
    gp.resize(n); live_rows.reserve(m); live_sides.reserve(2 * m);
    N.setZero(); Q.setIdentity(); hw = 0;
  }

  void reset() {
    if (lean) {  // only the slots the last solve used hold anything
      for (int k = 0; k < hw; ++k) { N.row(k).setZero(); Q.row(k).head(hw).setZero(); Q(k, k) = 1.0; }
      for (int k = 0; k < hw; ++k) { lam[k] = 0; sft[k] = 0; occ[k] = 0; sid[k] = -1; }
      for (int s : live_sides) inset[s] = 0;
      z.setZero(); hw = 0;
      p = -1; lam_p = 0; adding = false; done = false; infeasible = false; iter_limit = false; steps = 0;
      return;
    }
    z.setZero(); N.setZero(); Q.setIdentity(); lam.setZero(); sft.setZero();
    std::fill(occ.begin(), occ.end(), 0); std::fill(sid.begin(), sid.end(), -1);
    std::fill(inset.begin(), inset.end(), 0);
    p = -1; lam_p = 0; adding = false; done = false; infeasible = false; iter_limit = false; steps = 0;
  }

  // The most violated side (the next to add), or done.
  void pick() {
    if (done) return;
    double best = -1.0, worst_active = 0.0;
    int idx = -1;
    auto side = [&](int s) {
      const int i = s % m;
      double v = s < m ? (gz[i] - hi[i]) / (1 + std::fabs(hi[i])) : (lo[i] - gz[i]) / (1 + std::fabs(lo[i]));
      if (inset[s] && soft[i] == 0) worst_active = std::max(worst_active, std::fabs(v));
      if (inset[s]) v = -1.0;
      if (v > best) { best = v; idx = s; }
    };
    if (lean) {
      for (int i : live_rows) gz[i] = G.row(i).dot(z);
      for (int s : live_sides) side(s);
    } else {
      gz.noalias() = G * z;
      for (int s = 0; s < 2 * m; ++s) side(s);
    }
    const bool found = best > P->TOL_V;
    if (!adding) {
      p = found ? idx : -1;
      lam_p = 0.0;
    }
    const bool d = !adding && !found;
    adding = !d;
    done = d;
    if (d && worst_active > P->TOL_A) infeasible = true;  // an active hard side drifted off its bound
  }

  // One step along the side p: a full step adds it, a partial step drops a blocking side.
  void step() {
    if (lean) {
      gp = (p < m ? 1.0 : -1.0) * G.row(p % m).transpose();
      step_with(gp, hw);
    } else {
      Eigen::VectorXd g = (p < m ? 1.0 : -1.0) * G.row(p % m).transpose();
      step_with(g, K);
    }
  }

  // The step on the slots below kk (K, or hw for the lean solver: the same numbers).
  void step_with(const VectorXd& g, const int kk) {
    const int i = p % m;
    const double bnd = p < m ? hi[i] : -lo[i];
    const double soft_p = soft[i];
    // Cholesky of the slot Gram matrix (free slots hold 1 on the diagonal)
    if (!lean) L.setZero();
    for (int j = 0; j < kk; ++j) {
      double acc = Q(j, j);
      for (int k = 0; k < j; ++k) acc -= L(j, k) * L(j, k);
      L(j, j) = std::sqrt(std::max(acc, 1e-300));
      for (int a = j + 1; a < kk; ++a) {
        double s = Q(a, j);
        for (int k = 0; k < j; ++k) s -= L(a, k) * L(j, k);
        L(a, j) = s / L(j, j);
      }
    }
    if (lean) { for (int a = 0; a < kk; ++a) w[a] = N.row(a).dot(g); }
    else w.noalias() = N * g;
    for (int a = 0; a < kk; ++a) {
      double s = w[a];
      for (int k = 0; k < a; ++k) s -= L(a, k) * y[k];
      y[a] = s / L(a, a);
    }
    for (int a = kk - 1; a >= 0; --a) {
      double s = y[a];
      for (int k = a + 1; k < kk; ++k) s -= L(k, a) * r[k];
      r[a] = s / L(a, a);
    }
    dz = g;
    if (lean) { for (int a = 0; a < kk; ++a) dz -= r[a] * N.row(a).transpose(); }
    else dz.noalias() -= N.transpose() * r;
    const double gg = g.dot(g);
    const double denom = g.dot(dz) + soft_p;
    const double viol = g.dot(z) - bnd - soft_p * lam_p;
    int hard_count = 0;
    for (int k = 0; k < kk; ++k) hard_count += (occ[k] && sft[k] == 0) ? 1 : 0;
    const bool room = hard_count < n || soft_p > 0;
    const bool full_ok = denom > P->TOL_D * (gg + soft_p) && room;
    const double t1 = full_ok ? viol / denom : P->BIG;
    double t2 = P->BIG;
    int kdrop = -1;
    for (int k = 0; k < kk; ++k) {
      const double ratio = (occ[k] && r[k] > P->TOL_R) ? lam[k] / r[k] : P->BIG;
      if (ratio < t2) { t2 = ratio; kdrop = k; }
    }
    const bool inf = !full_ok && t2 >= P->BIG;
    const bool full = full_ok && t1 <= t2;
    const double t = inf ? 0.0 : std::min(t1, t2);
    int slot = -1;
    if (full)
      for (int k = 0; k < K && slot < 0; ++k)
        if (!occ[k]) slot = k;
    const bool overflow = full && slot < 0;
    if (inf || overflow) {  // refused: the state stays, marked done and infeasible
      adding = false; done = true; infeasible = true;
      return;
    }
    z.noalias() -= t * dz;
    const int drop = full ? -1 : kdrop;
    const int dropped_sid = drop >= 0 ? sid[drop] : -1;
    const int ku = lean ? std::max(kk, slot + 1) : K;  // the slots this step may change
    for (int k = 0; k < ku; ++k) {
      double lk = occ[k] && k < kk ? lam[k] - t * r[k] : 0.0;
      lam[k] = k == slot ? lam_p + t : (k == drop ? 0.0 : std::max(lk, 0.0));
    }
    if (slot >= 0) {
      for (int l = 0; l < ku; ++l) if (l != slot) { const double wl = l < kk ? w[l] : 0.0; Q(slot, l) = wl; Q(l, slot) = wl; }
      Q(slot, slot) = gg + soft_p;
      N.row(slot) = g.transpose();
      occ[slot] = 1; sid[slot] = p; sft[slot] = soft_p;
      inset[p] = 1;
    }
    if (drop >= 0) {
      Q.row(drop).setZero(); Q.col(drop).setZero(); Q(drop, drop) = 1.0;
      N.row(drop).setZero();
      occ[drop] = 0; sid[drop] = -1; sft[drop] = 0.0;
      if (dropped_sid >= 0) inset[dropped_sid] = 0;
    }
    if (lean) { hw = 0; for (int k = 0; k < K; ++k) if (occ[k]) hw = k + 1; }
    if (full) { p = -1; lam_p = 0.0; adding = false; }
    else { lam_p = lam_p + t; adding = true; }
    done = false;
    steps += 1;
  }

  // The chain of codegen/qp.py's qp_chain: the first pick, then at most max_iter iterations.
  void solve() {
    reset();
    pick();
    for (int it = 0; it < max_iter && !done; ++it) {
      step();
      pick();
    }
    if (!done) { infeasible = true; iter_limit = true; done = true; }
  }
};

struct Peer {
  int n, V;
  Model fm, bm;  // welded at the sole; on six base joints at rest
  Data fd, bd;
  VectorXd K, sg, qf, vf, af, qdd, u, u_nom, v, v0, tau_id, qs, qds, taus;
  MatrixXd Mjj, rows;  // rows: m x n (the QP's rows before scaling)
  VectorXd his, los, khi, klo;
  QP qp;
  Rk4 rk4;

  Peer(const char* path, int V_) : V(V_) {
    double g = 9.81;
    std::vector<Link> links = read_model(path, g);
    n = int(links.size()) - 1;
    add_tree(fm, links, 0, sg);
    const pin::SE3 I = pin::SE3::Identity();
    pin::JointIndex b = bm.addJoint(0, pin::JointModelPrismaticTpl<double, 0, 0>(), I, "base_px");
    b = bm.addJoint(b, pin::JointModelPrismaticTpl<double, 0, 1>(), I, "base_py");
    b = bm.addJoint(b, pin::JointModelPrismaticTpl<double, 0, 2>(), I, "base_pz");
    b = bm.addJoint(b, pin::JointModelRevoluteTpl<double, 0, 0>(), I, "base_rx");
    b = bm.addJoint(b, pin::JointModelRevoluteTpl<double, 0, 1>(), I, "base_ry");
    b = bm.addJoint(b, pin::JointModelRevoluteTpl<double, 0, 2>(), I, "base_rz");
    bm.appendBodyToJoint(b, inertia_of(links[0]), I);
    VectorXd sg_b;
    add_tree(bm, links, b, sg_b);
    fm.gravity.linear(Eigen::Vector3d(0.0, 0.0, -g));
    bm.gravity.linear(Eigen::Vector3d(0.0, 0.0, -g));
    fd = Data(fm);
    bd = Data(bm);
    K.resize(n);
    for (int i = 0; i < n; ++i) K[i] = links[i + 1].K;
    qf = VectorXd::Zero(n + 6); vf = qf; af = qf;
    qs.resize(n); qds.resize(n); taus.resize(n);
    qdd.resize(n); u.resize(n); u_nom.resize(n); v.resize(n); v0.resize(n); tau_id.resize(n);
    Mjj.resize(n, n);
    const int m = V + 7 + 2 * n;
    rows.resize(m, n); his.resize(m); los.resize(m); khi.resize(m); klo.resize(m);
    rk4.resize(3 * n);
  }

  int nrows() const { return V + 7 + 2 * n; }
  int nlog() const { return 4 * n + V + 21; }

  // switching rule (codegen/control.py switching_rule): bound c of g u <= c and whether imposed
  static void bound(const Params& P, double y, double kappa, double g_unom, double& c, bool& imposed) {
    if (P.switching == 1.0) {
      c = -kappa - y / P.dt;
      imposed = true;
    } else {
      c = -kappa - P.gamma * std::max(y, 0.0);
      imposed = y >= 0 && g_unom + kappa >= 0;
    }
  }

  // One controller step: v (n), u (n), log (nlog) of codegen/control_spatial.py.
  void controller(const double* xp, const double* des, const Params& P, double* vout, double* uout, double* log) {
    Eigen::Map<const VectorXd> q(xp, n), qd(xp + n, n), tau(xp + 2 * n, n);
    Eigen::Map<const VectorXd> q_d(des, n), qd_d(des + n, n), qdd_d(des + 2 * n, n), qddd_d(des + 3 * n, n);
    qs = sg.cwiseProduct(q); qds = sg.cwiseProduct(qd); taus = sg.cwiseProduct(tau);
    qdd = sg.cwiseProduct(pin::aba(fm, fd, qs, qds, taus));
    qf.tail(n) = qs; vf.tail(n) = qds; af.tail(n) = sg.cwiseProduct(qdd);
    pin::computeRNEADerivatives(bm, bd, qf, vf, af);
    const double* wr = bd.tau.data();  // f_x, f_y, f_z, n_x, n_y, n_z about the sole origin
    // rates of the wrench: dw/dqdd (rows of M, upper part; columns to our signs) and
    // kappa_w = dw/dq q' + dw/dq' q'' (the same in either coordinates)
    Eigen::Matrix<double, 6, Eigen::Dynamic> Gw = bd.M.topRightCorner(6, n) * sg.asDiagonal();
    Eigen::Matrix<double, 6, 1> kw = bd.dtau_dq.topRightCorner(6, n) * qds + bd.dtau_dv.topRightCorner(6, n) * af.tail(n);
    const double fx = wr[0], fy = wr[1], fz = wr[2], nx = wr[3], ny = wr[4], nz = wr[5];
    const double px = -ny / fz, py = nx / fz;
    // y6 = (p_x, p_y, f_x, f_y, f_z, n_z') and its differentials (rows of G6, entries of k6)
    auto dpx = [&](auto dnx, auto dny, auto dfz) { (void)dnx; return -(dny * fz - ny * dfz) / (fz * fz); };
    auto dpy = [&](auto dnx, auto dny, auto dfz) { (void)dny; return (dnx * fz - nx * dfz) / (fz * fz); };
    MatrixXd G6(6, n);
    VectorXd k6(6), y6(6);
    for (int j = 0; j < n + 1; ++j) {
      double dw[6];
      for (int k = 0; k < 6; ++k) dw[k] = j < n ? Gw(k, j) : kw[k];
      const double a_px = dpx(dw[3], dw[4], dw[2]), a_py = dpy(dw[3], dw[4], dw[2]);
      const double d[6] = {a_px, a_py, dw[0], dw[1], dw[2],
                           dw[5] - a_px * fy - px * dw[1] + a_py * fx + py * dw[0]};
      for (int k = 0; k < 6; ++k) {
        if (j < n) G6(k, j) = d[k];
        else k6[k] = d[k];
      }
    }
    y6 << px, py, fx, fy, fz, nz - px * fy + py * fx;
    u_nom = qddd_d + P.KA.cwiseProduct(qdd_d - qdd) + P.KD.cwiseProduct(qd_d - qd) + P.KP.cwiseProduct(q_d - q);
    const bool on = P.law > 0;
    const bool loaded = fz > 0;
    const double BIG = P.BIG;
    int r = 0;
    auto upper = [&](const VectorXd& g, double yv, double kap, bool use) {
      double c; bool imp;
      bound(P, yv, kap, g.dot(u_nom), c, imp);
      rows.row(r) = g.transpose();
      his[r] = (use && imp) ? c : BIG;
      los[r] = -BIG;
      khi[r] = 0; klo[r] = 0;
      ++r;
    };
    for (int i = 0; i < V; ++i) {
      const double ex = P.edge_n(0, i), ey = P.edge_n(1, i);
      VectorXd g = ex * G6.row(0).transpose() + ey * G6.row(1).transpose();
      upper(g, ex * y6[0] + ey * y6[1] - P.edge_d[i], ex * k6[0] + ey * k6[1], on && loaded);
    }
    upper(-G6.row(4).transpose(), P.f_min - fz, -k6[4], on && P.en_contact);
    const bool fr_on = on && loaded && P.en_friction;
    for (int k = 2; k <= 3; ++k)
      for (double sgn : {1.0, -1.0})
        upper(sgn * G6.row(k).transpose() - P.mu * G6.row(4).transpose(), sgn * y6[k] - P.mu * fz,
              sgn * k6[k] - P.mu * k6[4], fr_on);
    for (double sgn : {1.0, -1.0})
      upper(sgn * G6.row(5).transpose() - P.mu_yaw * G6.row(4).transpose(), sgn * y6[5] - P.mu_yaw * fz,
            sgn * k6[5] - P.mu_yaw * k6[4], fr_on);
    // joint box: the invariance functions of the position (relative degree 3) and speed (2) limits
    const double lq = P.lam_q, lv = P.lam_v;
    for (int j = 0; j < n; ++j) {
      struct C { double y, g, k; bool pos; };
      const C hi_c[2] = {{q[j] - P.q_hi[j] + 2 * qd[j] / lq + qdd[j] / (lq * lq), 1 / (lq * lq), qd[j] + 2 * qdd[j] / lq, true},
                         {qd[j] - P.qd_max[j] + qdd[j] / lv, 1 / lv, qdd[j], false}};
      const C lo_c[2] = {{P.q_lo[j] - q[j] - 2 * qd[j] / lq - qdd[j] / (lq * lq), -1 / (lq * lq), -qd[j] - 2 * qdd[j] / lq, true},
                         {-P.qd_max[j] - qd[j] - qdd[j] / lv, -1 / lv, -qdd[j], false}};
      double ch[2], cl[2];
      for (int s = 0; s < 2; ++s) {
        for (int side = 0; side < 2; ++side) {
          const C& c = side == 0 ? hi_c[s] : lo_c[s];
          double bb; bool imp;
          bound(P, c.y, c.k, c.g * u_nom[j], bb, imp);
          const bool use = on && (c.pos ? P.en_position : P.en_velocity) && imp;
          (side == 0 ? ch : cl)[s] = use ? bb / c.g : (side == 0 ? BIG : -BIG);
        }
      }
      rows.row(r).setZero(); rows(r, j) = 1.0;
      his[r] = std::min(ch[0], ch[1]); los[r] = std::max(cl[0], cl[1]);
      khi[r] = ch[1] < ch[0] ? 1 : 0; klo[r] = cl[1] > cl[0] ? 1 : 0;
      ++r;
    }
    // motor rows: torque (tau' = v - K tau, v = M u + v0) and input
    Mjj = bd.M.bottomRightCorner(n, n).selfadjointView<Eigen::Upper>();
    Mjj = sg.asDiagonal() * Mjj * sg.asDiagonal();
    tau_id = sg.cwiseProduct(bd.tau.tail(n));
    v0.noalias() = bd.dtau_dq.bottomRightCorner(n, n) * qds;
    v0.noalias() += bd.dtau_dv.bottomRightCorner(n, n) * af.tail(n);
    v0 = sg.cwiseProduct(v0) + K.cwiseProduct(tau_id);
    for (int j = 0; j < n; ++j) {
      const double k_tau = v0[j] - K[j] * tau[j];
      const double Mu = Mjj.row(j).dot(u_nom);
      double th, tl; bool timp, limp;
      bound(P, tau[j] - P.tau_max[j], k_tau, Mu, th, timp);
      bound(P, -P.tau_max[j] - tau[j], -k_tau, -Mu, tl, limp);
      const bool use_t = on && P.en_torque, use_i = on && P.en_input;
      const double t_hi = (use_t && timp) ? th : BIG, t_lo = (use_t && limp) ? -tl : -BIG;
      const double i_hi = use_i ? P.v_max[j] - v0[j] : BIG, i_lo = use_i ? -P.v_max[j] - v0[j] : -BIG;
      rows.row(r) = Mjj.row(j);
      his[r] = std::min(t_hi, i_hi); los[r] = std::max(t_lo, i_lo);
      khi[r] = i_hi < t_hi ? 1 : 0; klo[r] = i_lo > t_lo ? 1 : 0;
      ++r;
    }
    // scaled, normalised rows in z = W^-1 (u - u_nom) (codegen/control.py normalised_rows)
    const int m = nrows();
    const VectorXd sqd = (P.law == 3.0) ? VectorXd(P.w.cwiseProduct(P.w).cwiseSqrt()) : VectorXd::Ones(n);
    bool singular = on && !loaded;
    bool need = false;
    for (int i = 0; i < m; ++i) {
      VectorXd gs = rows.row(i).transpose().cwiseProduct(sqd);
      const double nu2 = gs.dot(gs);
      const bool degenerate = nu2 < P.sing_tol;
      const double nu = std::sqrt(degenerate ? 1.0 : nu2);
      const double gu0 = rows.row(i).dot(u_nom);
      const bool wanted = (his[i] < BIG && gu0 > his[i]) || (los[i] > -BIG && gu0 < los[i]);
      singular = singular || (degenerate && wanted);
      qp.G.row(i) = gs.transpose() / nu;
      const double h = (degenerate || his[i] >= BIG) ? BIG : (his[i] - gu0) / nu;
      const double l = (degenerate || los[i] <= -BIG) ? -BIG : (los[i] - gu0) / nu;
      qp.hi[i] = h; qp.lo[i] = l;
      need = need || (-h / (1 + std::fabs(h)) > P.TOL_V) || (l / (1 + std::fabs(l)) > P.TOL_V);
    }
    // the QP and its relaxation phases: phase k makes the lowest k priority levels soft
    double phase = 0, qsteps = 0;
    VectorXd zres = VectorXd::Zero(n);
    std::vector<int> ins(2 * m, 0);
    if (need) {
      phase = 4;
      for (int k = 0; k < 4; ++k) {
        for (int i = 0; i < m; ++i) {
          const int lv = i < V + 7 ? 1 : (i < V + 7 + n ? 2 : 3);
          qp.soft[i] = lv > 3 - k ? P.soft[lv] : 0.0;
        }
        qp.solve();
        qsteps = qp.steps;
        if (!qp.infeasible) {
          phase = k;
          zres = qp.z;
          ins = qp.inset;
          break;
        }
      }
    }
    const bool failed_all = phase > 3.5;
    u = failed_all ? u_nom : VectorXd(u_nom + sqd.cwiseProduct(zres));
    if (failed_all) std::fill(ins.begin(), ins.end(), 0);
    v = v0 + Mjj * u;
    std::memcpy(vout, v.data(), sizeof(double) * n);
    std::memcpy(uout, u.data(), sizeof(double) * n);
    // log: zmp, zmp_rate, edges, singular, wrench, qdd, u, u_nom, v, act (8), infeasible, qp_steps
    double* L = log;
    *L++ = px; *L++ = py;
    const Eigen::Vector2d prate = G6.topRows(2) * u + k6.head(2);  // a^T u - b with b = -kappa_p
    *L++ = prate[0]; *L++ = prate[1];
    for (int i = 0; i < V; ++i) *L++ = ins[i];
    *L++ = singular ? 1.0 : 0.0;
    for (int k = 0; k < 6; ++k) *L++ = wr[k];
    for (const VectorXd* x : {&qdd, &u, &u_nom, &v}) { std::memcpy(L, x->data(), sizeof(double) * n); L += n; }
    auto any = [&](int a, int b, int which) {  // which: 0 hi only, 1 (1 - k) weighted, 2 k weighted
      for (int i = a; i < b; ++i) {
        const double h = which == 0 ? 1.0 : (which == 1 ? 1 - khi[i] : khi[i]);
        const double l = which == 0 ? 0.0 : (which == 1 ? 1 - klo[i] : klo[i]);
        if (ins[i] * h + ins[m + i] * l > 0.5) return 1.0;
      }
      return 0.0;
    };
    const int box = V + 7, mot = V + 7 + n;
    *L++ = any(0, V, 0); *L++ = any(V, V + 1, 0); *L++ = any(V + 1, V + 5, 0); *L++ = any(V + 5, V + 7, 0);
    *L++ = any(box, box + n, 1); *L++ = any(box, box + n, 2);
    *L++ = any(mot, mot + n, 1); *L++ = any(mot, mot + n, 2);
    *L++ = phase; *L++ = qsteps;
  }

  // Plant right-hand side (q', q'', v - K tau) on the welded model.
  void rhs(const VectorXd& x, const double* vin, VectorXd& out) {
    Eigen::Map<const VectorXd> vv(vin, n);
    out.head(n) = x.segment(n, n);
    qs = sg.cwiseProduct(x.head(n)); qds = sg.cwiseProduct(x.segment(n, n)); taus = sg.cwiseProduct(x.tail(n));
    out.segment(n, n) = sg.cwiseProduct(pin::aba(fm, fd, qs, qds, taus));
    out.tail(n) = vv - K.cwiseProduct(x.tail(n));
  }

  // One RK4 step of length h with v held.
  void plant_step(const double* xp, const double* vin, double h, double* xnext) {
    rk4.step([this](const VectorXd& x, const double* v, VectorXd& out) { rhs(x, v, out); }, xp, vin, h, xnext);
  }

  void closed_loop(const double* xp, const double* des, const Params& P, double* xnext, double* log, double* vbuf,
                   double* ubuf) {
    controller(xp, des, P, vbuf, ubuf, log);
    plant_step(xp, vbuf, P.dt, xnext);
  }
};

// ------------------------------------------------------------------- the expert peer
// The same controller and closed loop as a Pinocchio expert would write them, on the welded
// model alone: aba (WORLD convention) gives q'' and leaves the bodies' world velocities,
// accelerations and forces, whose sum is the ground wrench; crba (WORLD) gives M and the
// composite inertias, whose action on the joints' world axes is dw/dq''; one O(n) sweep gives
// the time derivatives (at q''' = 0) of the torques and of the wrench; the rows of the limits
// are formed only while a limit is enabled; the QP (QP::lean) works over the occupied slots and
// the sides with a bound; the plant's first RK4 stage is the controller's q''. No heap
// allocation after construction.
//
// The dynamics (aba, crba, the sweep) are zmpg::ExpertDynamics (peer_expert.hpp).
struct ExpertPeer {
  int n, V;
  Model fm;
  Data pd;  // the plant's
  zmpg::ExpertDynamics dyn;
  VectorXd K, sg, qs, qds, taus, qdd, u, u_nom, v, v0, sqd, gs, grow;
  MatrixXd Mjj, rows, G6;  // rows: m x n before scaling
  VectorXd his, los, khi, klo;
  Eigen::Matrix<double, 6, 1> k6, y6, wr;
  QP qp;
  Rk4 rk4;

  ExpertPeer(const char* path, int V_) : V(V_) {
    double g = 9.81;
    std::vector<Link> links = read_model(path, g);
    n = int(links.size()) - 1;
    add_tree(fm, links, 0, sg);
    fm.gravity.linear(Eigen::Vector3d(0.0, 0.0, -g));
    pd = Data(fm);
    dyn.init(fm, inertia_of(links[0]));
    K.resize(n);
    for (int i = 0; i < n; ++i) K[i] = links[i + 1].K;
    for (VectorXd* x : {&qs, &qds, &taus, &qdd, &u, &u_nom, &v, &v0, &sqd, &gs, &grow}) x->resize(n);
    Mjj.resize(n, n); G6.resize(6, n);
    const int m = nrows();
    rows.resize(m, n); his.resize(m); los.resize(m); khi.resize(m); klo.resize(m);
    rk4.resize(3 * n);
  }

  int nrows() const { return V + 7 + 2 * n; }
  int nlog() const { return 4 * n + V + 21; }

  // q'', the wrench, M, dw/dq'' and the rates at q''' = 0 (zmpg::ExpertDynamics), in our coordinates.
  void dynamics(const double* xp) {
    Eigen::Map<const VectorXd> q(xp, n), qd(xp + n, n), tau(xp + 2 * n, n);
    qs = sg.cwiseProduct(q); qds = sg.cwiseProduct(qd); taus = sg.cwiseProduct(tau);
    dyn.run(fm, qs, qds, taus);
    qdd = sg.cwiseProduct(dyn.fd.ddq);
    wr.head<3>() = dyn.w.linear(); wr.tail<3>() = dyn.w.angular();
    for (int a = 0; a < n; ++a)
      for (int b = 0; b < n; ++b) Mjj(a, b) = dyn.M(a, b) * sg[a] * sg[b];
    v0 = sg.cwiseProduct(dyn.tdot) + K.cwiseProduct(tau);
    for (int k = 0; k < n; ++k) {
      double dw[6];
      for (int r = 0; r < 6; ++r) dw[r] = sg[k] * dyn.Gw(r, k);
      chain(dw, k);
    }
    double kw[6];
    for (int r = 0; r < 3; ++r) { kw[r] = dyn.wdot.linear()[r]; kw[3 + r] = dyn.wdot.angular()[r]; }
    chain(kw, -1);
    const double fx = wr[0], fy = wr[1], fz = wr[2], nx = wr[3], ny = wr[4], nz = wr[5];
    const double px = -ny / fz, py = nx / fz;
    y6 << px, py, fx, fy, fz, nz - px * fy + py * fx;
  }

  // The rates of y6 = (p_x, p_y, f_x, f_y, f_z, n_z') from a rate dw of the wrench: column k of
  // G6, or (k = -1) k6.
  void chain(const double* dw, int k) {
    const double fx = wr[0], fy = wr[1], fz = wr[2], nx = wr[3], ny = wr[4];
    const double px = -ny / fz, py = nx / fz;
    const double a_px = -(dw[4] * fz - ny * dw[2]) / (fz * fz), a_py = (dw[3] * fz - nx * dw[2]) / (fz * fz);
    const double d[6] = {a_px, a_py, dw[0], dw[1], dw[2], dw[5] - a_px * fy - px * dw[1] + a_py * fx + py * dw[0]};
    for (int r = 0; r < 6; ++r) (k >= 0 ? G6(r, k) : k6[r]) = d[r];
  }

  // One controller step: v (n), u (n), log (nlog) of codegen/control_spatial.py.
  void controller(const double* xp, const double* des, const Params& P, double* vout, double* uout, double* log) {
    Eigen::Map<const VectorXd> q(xp, n), qd(xp + n, n), tau(xp + 2 * n, n);
    Eigen::Map<const VectorXd> q_d(des, n), qd_d(des + n, n), qdd_d(des + 2 * n, n), qddd_d(des + 3 * n, n);
    dynamics(xp);
    u_nom = qddd_d + P.KA.cwiseProduct(qdd_d - qdd) + P.KD.cwiseProduct(qd_d - qd) + P.KP.cwiseProduct(q_d - q);
    const bool on = P.law > 0, loaded = y6[4] > 0;
    const double BIG = P.BIG;
    const int m = nrows();
    qp.live_rows.clear();
    int r = 0;
    auto upper = [&](const double* c, double yv, bool use) {  // the row c . G6, y = yv, kappa = c . k6
      grow.setZero();
      double kap = 0;
      for (int a = 0; a < 6; ++a) if (c[a] != 0) { grow += c[a] * G6.row(a).transpose(); kap += c[a] * k6[a]; }
      double cb; bool imp;
      Peer::bound(P, yv, kap, grow.dot(u_nom), cb, imp);
      rows.row(r) = grow.transpose();
      his[r] = (use && imp) ? cb : BIG; los[r] = -BIG; khi[r] = 0; klo[r] = 0;
      ++r;
    };
    for (int i = 0; i < V; ++i) {
      const double c[6] = {P.edge_n(0, i), P.edge_n(1, i), 0, 0, 0, 0};
      upper(c, c[0] * y6[0] + c[1] * y6[1] - P.edge_d[i], on && loaded);
    }
    { const double c[6] = {0, 0, 0, 0, -1, 0}; upper(c, P.f_min - y6[4], on && P.en_contact); }
    const bool fr_on = on && loaded && P.en_friction;
    for (int k = 2; k <= 3; ++k)
      for (double sgn : {1.0, -1.0}) {
        double c[6] = {0, 0, 0, 0, -P.mu, 0}; c[k] = sgn;
        upper(c, sgn * y6[k] - P.mu * y6[4], fr_on);
      }
    for (double sgn : {1.0, -1.0}) {
      const double c[6] = {0, 0, 0, 0, -P.mu_yaw, sgn};
      upper(c, sgn * y6[5] - P.mu_yaw * y6[4], fr_on);
    }
    const bool limits = on && (P.en_position || P.en_velocity || P.en_torque || P.en_input);
    for (int j = 0; j < 2 * n; ++j) { his[r + j] = BIG; los[r + j] = -BIG; khi[r + j] = 0; klo[r + j] = 0; }
    if (limits) {
      const double lq = P.lam_q, lv = P.lam_v;
      for (int j = 0; j < n; ++j, ++r) {  // joint box (the position and the speed invariance functions)
        const double yh[2] = {q[j] - P.q_hi[j] + 2 * qd[j] / lq + qdd[j] / (lq * lq), qd[j] - P.qd_max[j] + qdd[j] / lv};
        const double yl[2] = {P.q_lo[j] - q[j] - 2 * qd[j] / lq - qdd[j] / (lq * lq), -P.qd_max[j] - qd[j] - qdd[j] / lv};
        const double gh[2] = {1 / (lq * lq), 1 / lv}, kh[2] = {qd[j] + 2 * qdd[j] / lq, qdd[j]};
        const bool en[2] = {P.en_position, P.en_velocity};
        double ch[2], cl[2];
        for (int s = 0; s < 2; ++s) {
          double bb; bool imp;
          Peer::bound(P, yh[s], kh[s], gh[s] * u_nom[j], bb, imp);
          ch[s] = (on && en[s] && imp) ? bb / gh[s] : BIG;
          Peer::bound(P, yl[s], -kh[s], -gh[s] * u_nom[j], bb, imp);
          cl[s] = (on && en[s] && imp) ? bb / -gh[s] : -BIG;
        }
        rows.row(r).setZero(); rows(r, j) = 1.0;
        his[r] = std::min(ch[0], ch[1]); los[r] = std::max(cl[0], cl[1]);
        khi[r] = ch[1] < ch[0] ? 1 : 0; klo[r] = cl[1] > cl[0] ? 1 : 0;
      }
      for (int j = 0; j < n; ++j, ++r) {  // motor rows: torque (tau' = v - K tau, v = M u + v0) and input
        const double k_tau = v0[j] - K[j] * tau[j];
        const double Mu = Mjj.row(j).dot(u_nom);
        double th, tl; bool timp, limp;
        Peer::bound(P, tau[j] - P.tau_max[j], k_tau, Mu, th, timp);
        Peer::bound(P, -P.tau_max[j] - tau[j], -k_tau, -Mu, tl, limp);
        const bool use_t = on && P.en_torque, use_i = on && P.en_input;
        const double t_hi = (use_t && timp) ? th : BIG, t_lo = (use_t && limp) ? -tl : -BIG;
        const double i_hi = use_i ? P.v_max[j] - v0[j] : BIG, i_lo = use_i ? -P.v_max[j] - v0[j] : -BIG;
        rows.row(r) = Mjj.row(j);
        his[r] = std::min(t_hi, i_hi); los[r] = std::max(t_lo, i_lo);
        khi[r] = i_hi < t_hi ? 1 : 0; klo[r] = i_lo > t_lo ? 1 : 0;
      }
    }
    // scaled, normalised rows in z = W^-1 (u - u_nom), the rows with a bound only
    if (P.law == 3.0) sqd = P.w.cwiseAbs(); else sqd.setOnes();
    bool singular = on && !loaded, need = false;
    const int formed = limits ? m : V + 7;
    for (int i = 0; i < formed; ++i) {
      if (his[i] >= BIG && los[i] <= -BIG) { qp.hi[i] = BIG; qp.lo[i] = -BIG; continue; }
      gs = rows.row(i).transpose().cwiseProduct(sqd);
      const double nu2 = gs.dot(gs);
      const bool degenerate = nu2 < P.sing_tol;
      const double nu = std::sqrt(degenerate ? 1.0 : nu2);
      const double gu0 = rows.row(i).dot(u_nom);
      const bool wanted = (his[i] < BIG && gu0 > his[i]) || (los[i] > -BIG && gu0 < los[i]);
      singular = singular || (degenerate && wanted);
      const double h = (degenerate || his[i] >= BIG) ? BIG : (his[i] - gu0) / nu;
      const double l = (degenerate || los[i] <= -BIG) ? -BIG : (los[i] - gu0) / nu;
      qp.hi[i] = h; qp.lo[i] = l;
      if (h < BIG || l > -BIG) { qp.G.row(i) = gs.transpose() / nu; qp.live_rows.push_back(i); }
      need = need || (-h / (1 + std::fabs(h)) > P.TOL_V) || (l / (1 + std::fabs(l)) > P.TOL_V);
    }
    for (int i = formed; i < m; ++i) { qp.hi[i] = BIG; qp.lo[i] = -BIG; }
    double phase = 0, qsteps = 0;
    u = u_nom;
    bool solved = false;
    if (need) {
      qp.live_sides.clear();
      for (int i : qp.live_rows) if (qp.hi[i] < BIG) qp.live_sides.push_back(i);
      for (int i : qp.live_rows) if (qp.lo[i] > -BIG) qp.live_sides.push_back(m + i);
      phase = 4;
      for (int k = 0; k < 4; ++k) {
        for (int i = 0; i < m; ++i) {
          const int lv = i < V + 7 ? 1 : (i < V + 7 + n ? 2 : 3);
          qp.soft[i] = lv > 3 - k ? P.soft[lv] : 0.0;
        }
        qp.solve();
        qsteps = qp.steps;
        if (!qp.infeasible) { phase = k; solved = true; break; }
      }
      if (solved) u += sqd.cwiseProduct(qp.z);
    }
    v = v0; v.noalias() += Mjj * u;
    std::memcpy(vout, v.data(), sizeof(double) * n);
    std::memcpy(uout, u.data(), sizeof(double) * n);
    double* L = log;
    *L++ = y6[0]; *L++ = y6[1];
    const double pr0 = G6.row(0).dot(u) + k6[0], pr1 = G6.row(1).dot(u) + k6[1];
    *L++ = pr0; *L++ = pr1;
    auto ins = [&](int s) { return solved ? qp.inset[s] : 0; };
    for (int i = 0; i < V; ++i) *L++ = ins(i);
    *L++ = singular ? 1.0 : 0.0;
    for (int k = 0; k < 6; ++k) *L++ = wr[k];
    for (const VectorXd* x : {&qdd, &u, &u_nom, &v}) { std::memcpy(L, x->data(), sizeof(double) * n); L += n; }
    auto any = [&](int a, int b, int which) {
      for (int i = a; i < b; ++i) {
        const double h = which == 0 ? 1.0 : (which == 1 ? 1 - khi[i] : khi[i]);
        const double l = which == 0 ? 0.0 : (which == 1 ? 1 - klo[i] : klo[i]);
        if (ins(i) * h + ins(m + i) * l > 0.5) return 1.0;
      }
      return 0.0;
    };
    const int box = V + 7, mot = V + 7 + n;
    *L++ = any(0, V, 0); *L++ = any(V, V + 1, 0); *L++ = any(V + 1, V + 5, 0); *L++ = any(V + 5, V + 7, 0);
    *L++ = any(box, box + n, 1); *L++ = any(box, box + n, 2);
    *L++ = any(mot, mot + n, 1); *L++ = any(mot, mot + n, 2);
    *L++ = phase; *L++ = qsteps;
  }

  // Plant right-hand side (q', q'', v - K tau) on the welded model.
  void rhs(const VectorXd& x, const double* vin, VectorXd& out) {
    Eigen::Map<const VectorXd> vv(vin, n);
    out.head(n) = x.segment(n, n);
    qs = sg.cwiseProduct(x.head(n)); qds = sg.cwiseProduct(x.segment(n, n)); taus = sg.cwiseProduct(x.tail(n));
    out.segment(n, n) = sg.cwiseProduct(pin::aba(fm, pd, qs, qds, taus));
    out.tail(n) = vv - K.cwiseProduct(x.tail(n));
  }

  void plant_step(const double* xp, const double* vin, double h, double* xnext) {
    rk4.step([this](const VectorXd& x, const double* v, VectorXd& out) { rhs(x, v, out); }, xp, vin, h, xnext);
  }

  // The controller, then the plant from its own q'' (the first RK4 stage needs no aba).
  void closed_loop(const double* xp, const double* des, const Params& P, double* xnext, double* log, double* vbuf,
                   double* ubuf) {
    controller(xp, des, P, vbuf, ubuf, log);
    Eigen::Map<const VectorXd> qd(xp + n, n), tau(xp + 2 * n, n), vv(vbuf, n);
    rk4.k1.head(n) = qd; rk4.k1.segment(n, n) = qdd; rk4.k1.tail(n) = vv - K.cwiseProduct(tau);
    rk4.from_k1([this](const VectorXd& x, const double* v, VectorXd& out) { rhs(x, v, out); }, xp, vbuf, P.dt, xnext);
  }
};

struct Input {
  int n = 0, V = 0, n_probe = 0, K = 0, max_iter = 0;
  long N = 0, P = 0;
  std::vector<double> x0, des, gen_p, probes;
  Params prm;
};

Input read_input(const char* path) {
  const std::vector<double> buf = read_doubles(path, 7);
  Input in;
  in.n = int(buf[0]); in.N = long(buf[1]); in.P = long(buf[2]); in.V = int(buf[3]); in.n_probe = int(buf[4]);
  in.K = int(buf[5]); in.max_iter = int(buf[6]);
  const int n = in.n, V = in.V;
  const size_t nprm = size_t(9 * n + 3 * V + 24);
  const size_t need = 7 + 3 * n + 4 * n * in.N + nprm + in.P + size_t(in.n_probe) * 7 * n;
  check_count(path, buf.size(), need);
  const double* p = buf.data() + 7;
  in.x0.assign(p, p + 3 * n); p += 3 * n;
  in.des.assign(p, p + 4 * n * in.N); p += 4 * n * in.N;
  Params& P = in.prm;
  for (VectorXd* x : {&P.KP, &P.KD, &P.KA, &P.w}) { *x = Eigen::Map<const VectorXd>(p, n); p += n; }
  P.law = *p++; P.switching = *p++; P.dt = *p++; P.gamma = *p++; P.sing_tol = *p++;
  P.en_contact = *p++ > 0.5; P.en_friction = *p++ > 0.5; P.en_position = *p++ > 0.5;
  P.en_velocity = *p++ > 0.5; P.en_torque = *p++ > 0.5; P.en_input = *p++ > 0.5;
  P.f_min = *p++; P.mu = *p++; P.lam_q = *p++; P.lam_v = *p++;
  for (VectorXd* x : {&P.q_lo, &P.q_hi, &P.qd_max, &P.tau_max, &P.v_max}) { *x = Eigen::Map<const VectorXd>(p, n); p += n; }
  P.edge_n = Eigen::Map<const MatrixXd>(p, 2, V); p += 2 * V;
  P.edge_d = Eigen::Map<const VectorXd>(p, V); p += V;
  P.mu_yaw = *p++;
  P.BIG = *p++; P.TOL_V = *p++; P.TOL_D = *p++; P.TOL_A = *p++; P.TOL_R = *p++;
  P.soft[0] = 0.0; P.soft[1] = *p++; P.soft[2] = *p++; P.soft[3] = *p++;
  in.gen_p.assign(p, p + in.P); p += in.P;
  in.probes.assign(p, p + size_t(in.n_probe) * 7 * n);
  return in;
}

Peer* make_peer(const char* model, Input& in) {
  Peer* peer = new Peer(model, in.V);
  peer->qp.init(peer->n, peer->nrows(), in.K, in.max_iter, &in.prm);
  return peer;
}

ExpertPeer* make_expert(const char* model, Input& in) {
  ExpertPeer* peer = new ExpertPeer(model, in.V);
  peer->qp.init(peer->n, peer->nrows(), in.K, in.max_iter, &in.prm);
  peer->qp.lean = true;
  return peer;
}

template <class P>
int run_with(P& peer, const Input& in, const char* output) {
  if (check_n(in.n, peer.n)) return 2;
  const int n = in.n, nl = peer.nlog();
  std::vector<double> X(size_t(3 * n) * (in.N + 1)), L(size_t(nl) * in.N), vb(n), ub(n);
  std::copy(in.x0.begin(), in.x0.end(), X.begin());
  for (long k = 0; k < in.N; ++k)
    peer.closed_loop(&X[3 * n * k], &in.des[4 * n * k], in.prm, &X[3 * n * (k + 1)], &L[nl * k], vb.data(), ub.data());
  return write_doubles(output, {&X, &L});
}

int cmd_run(const char* model, const char* input, const char* output, bool expert) {
  Input in = read_input(input);
  return expert ? run_with(*make_expert(model, in), in, output) : run_with(*make_peer(model, in), in, output);
}

template <class P>
int steps_with(P& peer, const Input& in, const char* output) {
  if (check_n(in.n, peer.n)) return 2;
  const int n = in.n, nl = peer.nlog();
  const size_t row = size_t(2 * n + nl + 3 * n);
  std::vector<double> out(row * in.n_probe);
  for (int k = 0; k < in.n_probe; ++k) {
    const double* xp = &in.probes[size_t(k) * 7 * n];
    double* o = &out[row * k];
    peer.controller(xp, xp + 3 * n, in.prm, o, o + n, o + 2 * n);
    peer.plant_step(xp, o, in.prm.dt, o + 2 * n + nl);
  }
  return write_doubles(output, {&out});
}

int cmd_steps(const char* model, const char* input, const char* output, bool expert) {
  Input in = read_input(input);
  return expert ? steps_with(*make_expert(model, in), in, output) : steps_with(*make_peer(model, in), in, output);
}

// Both peers and (with LIB) the generated functions, interleaved repeat by repeat: the closed
// loop over the input's steps, then the controller and the plant step at each probe state.
int cmd_time(const char* model, const char* input, int repeats, const char* libpath) {
  Input in = read_input(input);
  Peer& peer = *make_peer(model, in);
  ExpertPeer& expert = *make_expert(model, in);
  if (check_n(in.n, peer.n)) return 2;
  const int n = in.n, nl = peer.nlog();
  const long N = in.N;
  std::vector<double> X(size_t(3 * n) * (N + 1)), L(size_t(nl) * N), vb(n), ub(n);
  auto loop_of = [&](auto& pr) {
    return [&]() {
      std::copy(in.x0.begin(), in.x0.end(), X.begin());
      for (long k = 0; k < N; ++k)
        pr.closed_loop(&X[3 * n * k], &in.des[4 * n * k], in.prm, &X[3 * n * (k + 1)], &L[nl * k], vb.data(),
                       ub.data());
      escape(X);
    };
  };
  void* lib = nullptr;
  GenFun gcl, gct, gps;
  if (libpath) {
    lib = open_library(libpath);
    if (!lib) return 2;
    if (!gcl.load(lib, "closed_loop") || !gct.load(lib, "controller") || !gps.load(lib, "plant_step")) {
      std::fprintf(stderr, "no closed_loop / controller / plant_step in %s\n", libpath);
      return 2;
    }
  }
  std::vector<double> GX(size_t(3 * n) * (N + 1)), GL(size_t(nl) * N + 64);
  std::vector<std::function<void()>> loops = {loop_of(peer), loop_of(expert)};
  if (lib) loops.push_back([&]() { gen_closed_loop(gcl, in.x0, in.des, in.gen_p, n, N, nl, GX, GL); });
  std::vector<std::vector<double>> T;
  time_interleaved(loops, repeats, N, T);
  // Controller and plant step at each probe state, interleaved per repeat likewise.
  const double step_s = *std::min_element(T[0].begin(), T[0].end());
  const long calls = std::max(50L, long(0.02 / step_s));
  std::vector<double> lg(nl), xn(3 * n), gv(n + 8), gu(n + 8), glg(nl + 64), gxn(3 * n + 8);
  std::ostringstream probes;
  probes << "[";
  for (int k = 0; k < in.n_probe; ++k) {
    const double* xp = &in.probes[size_t(k) * 7 * n];
    const double* dk = xp + 3 * n;
    peer.controller(xp, dk, in.prm, vb.data(), ub.data(), lg.data());
    std::vector<double> vk(vb);
    if (lib) {
      gct.arg[0] = xp; gct.arg[1] = dk; gct.arg[2] = in.gen_p.data();
      gct.res[0] = gv.data(); gct.res[1] = gu.data(); gct.res[2] = glg.data();
      gps.arg[0] = xp; gps.arg[1] = vk.data(); gps.arg[2] = &in.prm.dt; gps.res[0] = gxn.data();
    }
    std::vector<std::function<void()>> ctrl = {
        [&]() { peer.controller(xp, dk, in.prm, vb.data(), ub.data(), lg.data()); escape(lg); },
        [&]() { expert.controller(xp, dk, in.prm, vb.data(), ub.data(), lg.data()); escape(lg); }};
    std::vector<std::function<void()>> plant = {
        [&]() { peer.plant_step(xp, vk.data(), in.prm.dt, xn.data()); escape(xn); },
        [&]() { expert.plant_step(xp, vk.data(), in.prm.dt, xn.data()); escape(xn); }};
    if (lib) {
      ctrl.push_back([&]() { gct.call(); escape(glg); });
      plant.push_back([&]() { gps.call(); escape(gxn); });
    }
    std::vector<std::vector<double>> C, Pl;
    time_calls(ctrl, plant, repeats, calls, C, Pl);
    probes << (k ? ", " : "") << "{\"qp_steps\": " << lg[nl - 1] << ", \"peer_controller_us\": " << json_list(C[0], 1e6)
           << ", \"peer_plant_step_us\": " << json_list(Pl[0], 1e6)
           << ", \"expert_controller_us\": " << json_list(C[1], 1e6)
           << ", \"expert_plant_step_us\": " << json_list(Pl[1], 1e6);
    if (lib)
      probes << ", \"generated_controller_us\": " << json_list(C[2], 1e6) << ", \"generated_plant_step_us\": "
             << json_list(Pl[2], 1e6);
    probes << "}";
  }
  probes << "]";
  std::ostringstream js;
  js << "{\"n\": " << n << ", \"steps\": " << N << ", \"repeats\": " << repeats << ", \"calls\": " << calls
     << closed_loop_json(T[0], lib ? T[2] : std::vector<double>(), lib != nullptr)
     << ", \"expert_closed_loop_step_us\": " << json_list(T[1], 1e6);
  js << ", \"probes\": " << probes.str() << "}";
  std::cout << js.str() << std::endl;
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  const bool expert = argc >= 6 && std::strcmp(argv[5], "expert") == 0;
  if (argc >= 5 && std::strcmp(argv[1], "run") == 0) return cmd_run(argv[2], argv[3], argv[4], expert);
  if (argc >= 5 && std::strcmp(argv[1], "steps") == 0) return cmd_steps(argv[2], argv[3], argv[4], expert);
  if (argc >= 5 && std::strcmp(argv[1], "time") == 0)
    return cmd_time(argv[2], argv[3], std::atoi(argv[4]), argc >= 6 ? argv[5] : nullptr);
  std::fprintf(stderr, "usage: %s run|steps MODEL INPUT OUTPUT [expert] | time MODEL INPUT REPEATS [LIB]\n", argv[0]);
  return 2;
}
