#!/usr/bin/env python3
"""Train and export egopose's sequence-VAE motion priors (PRIOR_CONTRACT.md, models/train/README.md).

    train   --frame local|global --latent D --hidden H --epochs E --seed S --run DIR
            trains on DIR/../<windows>/train_<frame>.npy, logs progress lines, checkpoints to
            DIR/ckpt.pkl every few epochs and resumes from it (same seed -> same numbers).
    export  --run DIR --frame local|global --out models/prior
            writes <frame>_vae.safetensors, <frame>_decoder.onnx, parity_<frame>.json and
            prints a JSON summary (sizes, sha256, validation MPJPE) for the manifest.

Architecture (format egopose-seqvae-v2; leaky slope 0.2, "same" kernel-3 convs over 10 frames):
    enc: conv(C->H) lrelu conv(H->H) lrelu flatten(channel-major) -> dense mu, dense logvar (D)
         mu += enc.lin.w @ x_n (linear skip over the flattened [T][C] window)
    dec: dense(D->H*T) lrelu reshape [H][T] conv(H->H) lrelu conv(H->C)
         y_n += dec.lin.w @ z (linear skip to the flattened [T][C] window)
The linear skips start as whitened PCA of the training windows (encoder = projection, decoder =
basis scaled by the square root of each component's variance, so z ~ N(0, I) decodes to the
data's covariance): the conv paths then learn what a linear basis of size D cannot, and the
VAE starts at, and can only improve on, the PCA error (v1, without the skips, needed 500 epochs
to reach it).
Inputs are normalised per feature with the training set's mean/std (stored in the weights);
the loss is in metres: SSE_window / (2 sigma_x^2) + beta * KL, sigma_x = --sigma-m.
"""
import argparse
import hashlib
import json
import os
import pickle
import sys
import time

import numpy as np

T, J, C = 10, 15, 45
SLOPE = 0.2
RECIPE = "models/train/train_prior.py"


def log(*a):
    print(time.strftime("%H:%M:%S"), *a, flush=True)


# ---------------------------------------------------------------- model (jax)
def pca_init(x, mean, std, D):
    """Whitened PCA of the training windows x [N, T, C] (metres) as the linear skips, in the
    normalised units the network works in: dec.lin.w = diag(1/std) U sqrt(lam),
    enc.lin.w = diag(1/sqrt(lam)) U^T diag(std) (U: top-D eigenvectors of the covariance of
    x - mean about the per-feature mean, lam: their variances)."""
    xc = (x - mean).reshape(len(x), T * C).astype(np.float64)
    cov = xc.T @ xc / len(xc)
    lam, u = np.linalg.eigh(cov)
    order = np.argsort(lam)[::-1][:D]
    lam, u = np.maximum(lam[order], 1e-12), u[:, order]
    s_tc = np.tile(std.astype(np.float64), T)  # std of feature (t, c) = std[c]
    dec = (u * np.sqrt(lam)[None, :]) / s_tc[:, None]
    enc = (u.T / np.sqrt(lam)[:, None]) * s_tc[None, :]
    return enc.astype(np.float32), dec.astype(np.float32)


def init_params(key, D, H, skip=None):
    import jax
    import jax.numpy as jnp

    def lin(k, shape, fan_in):
        # He-style init for leaky ReLU
        return jax.random.normal(k, shape, jnp.float32) * np.sqrt(2.0 / fan_in)

    ks = jax.random.split(key, 7)
    if skip is None:
        lin_enc, lin_dec = np.zeros((D, T * C), np.float32), np.zeros((T * C, D), np.float32)
    else:
        lin_enc, lin_dec = skip
    p = {
        "enc.conv0.w": lin(ks[0], (H, C, 3), C * 3),
        "enc.conv0.b": jnp.zeros((H,), jnp.float32),
        "enc.conv1.w": lin(ks[1], (H, H, 3), H * 3),
        "enc.conv1.b": jnp.zeros((H,), jnp.float32),
        "enc.mu.w": lin(ks[2], (D, H * T), H * T) * 0.05,
        "enc.mu.b": jnp.zeros((D,), jnp.float32),
        "enc.logvar.w": lin(ks[3], (D, H * T), H * T) * 0.1,
        "enc.logvar.b": jnp.full((D,), -4.0, jnp.float32),
        "dec.fc.w": lin(ks[4], (H * T, D), D),
        "dec.fc.b": jnp.zeros((H * T,), jnp.float32),
        "dec.conv0.w": lin(ks[5], (H, H, 3), H * 3),
        "dec.conv0.b": jnp.zeros((H,), jnp.float32),
        "dec.conv1.w": lin(ks[6], (C, H, 3), H * 3) * 0.05,
        "dec.conv1.b": jnp.zeros((C,), jnp.float32),
        "enc.lin.w": jnp.asarray(lin_enc),
        "dec.lin.w": jnp.asarray(lin_dec),
    }
    return p


def lrelu(x):
    import jax.numpy as jnp

    return jnp.where(x >= 0, x, SLOPE * x)


def conv1d(x, w, b):
    """x [N, in, T], w [out, in, 3]: y[o][t] = b[o] + sum_i,k w[o][i][k] x[i][t+k-1], zero pad.

    Written as three shifted matrix products (no lax.conv) so that the ONNX export is plain
    MatMul/Add/Slice/Concat that any runtime (tract included) reads the same way."""
    import jax.numpy as jnp

    xp = jnp.pad(x, ((0, 0), (0, 0), (1, 1)))
    y = b[None, :, None]
    for k in range(3):
        y = y + jnp.einsum("oi,nit->not", w[:, :, k], xp[:, :, k : k + T])
    return y


def encode(p, x_n):
    """x_n [N, T, C] normalised -> mu, logvar [N, D]."""
    h = jnp_t(x_n)
    h = lrelu(conv1d(h, p["enc.conv0.w"], p["enc.conv0.b"]))
    h = lrelu(conv1d(h, p["enc.conv1.w"], p["enc.conv1.b"]))
    f = h.reshape(h.shape[0], -1)  # channel-major: f[c*T + t] = h[c][t]
    mu = f @ p["enc.mu.w"].T + p["enc.mu.b"] + x_n.reshape(x_n.shape[0], -1) @ p["enc.lin.w"].T
    logvar = f @ p["enc.logvar.w"].T + p["enc.logvar.b"]
    return mu, logvar


def decode(p, z):
    """z [N, D] -> y_n [N, T, C] normalised."""
    H = p["dec.conv0.w"].shape[0]
    g = lrelu(z @ p["dec.fc.w"].T + p["dec.fc.b"]).reshape(z.shape[0], H, T)
    g = lrelu(conv1d(g, p["dec.conv0.w"], p["dec.conv0.b"]))
    y = conv1d(g, p["dec.conv1.w"], p["dec.conv1.b"])
    return jnp_t(y) + (z @ p["dec.lin.w"].T).reshape(z.shape[0], T, C)


def jnp_t(x):
    import jax.numpy as jnp

    return jnp.transpose(x, (0, 2, 1))


def decoder_macs(D, H):
    return D * H * T + H * H * 3 * T + C * H * 3 * T + T * C * D


def encoder_macs(D, H):
    return C * H * 3 * T + H * H * 3 * T + D * H * T + D * T * C


# ---------------------------------------------------------------- data
def load(windows, split, frame):
    path = os.path.join(windows, f"{split}_{frame}.npy")
    a = np.load(path)
    if a.ndim != 3 or a.shape[1:] != (T, C) or a.dtype != np.float32:
        sys.exit(f"{path}: expected [N, {T}, {C}] float32, got {a.shape} {a.dtype}")
    if not np.isfinite(a).all():
        sys.exit(f"{path}: non-finite values")
    return a


def mpjpe_mm(a, b):
    """Mean per-joint position error, mm, over windows, frames and joints."""
    d = (a - b).reshape(-1, T, J, 3)
    return float(np.sqrt((d.astype(np.float64) ** 2).sum(-1)).mean() * 1e3)


# ---------------------------------------------------------------- train
def train(args):
    import jax
    import jax.numpy as jnp
    import optax

    jax.config.update("jax_default_matmul_precision", "highest")
    os.makedirs(args.run, exist_ok=True)
    x = load(args.windows, "train", args.frame)
    xv = load(args.windows, "val", args.frame)
    mean = x.reshape(-1, C).mean(0).astype(np.float32)
    std = np.maximum(x.reshape(-1, C).std(0), 1e-3).astype(np.float32)
    D, H = args.latent, args.hidden
    n = x.shape[0]
    steps_per_epoch = n // args.batch
    total = steps_per_epoch * args.epochs
    sched = optax.warmup_cosine_decay_schedule(0.0, args.lr, min(500, total // 20), total, args.lr * 0.01)
    opt = optax.adam(sched)
    ckpt = os.path.join(args.run, "ckpt.pkl")
    cfg = dict(arch="seqvae-v2-linear-skip", frame=args.frame, latent=D, hidden=H, epochs=args.epochs, seed=args.seed,
               batch=args.batch, lr=args.lr, sigma_m=args.sigma_m, beta=args.beta,
               windows=args.windows, n_train=int(n), n_val=int(xv.shape[0]))
    if os.path.exists(ckpt):
        with open(ckpt, "rb") as f:
            st = pickle.load(f)
        if st["cfg"] != cfg:
            sys.exit(f"{ckpt}: saved with another configuration {st['cfg']}, asked {cfg}")
        params = jax.tree_util.tree_map(jnp.asarray, st["params"])
        ostate = jax.tree_util.tree_map(jnp.asarray, st["opt"])
        epoch0 = st["epoch"]
        secs0 = st.get("train_seconds", 0.0)
        log(f"resumed {ckpt} at epoch {epoch0}")
    else:
        params = init_params(jax.random.PRNGKey(args.seed), D, H, pca_init(x, mean, std, D))
        ostate = opt.init(params)
        epoch0 = 0
        secs0 = 0.0
    command = "python " + " ".join([RECIPE] + sys.argv[1:])
    mean_j, std_j = jnp.asarray(mean), jnp.asarray(std)
    c1 = 1.0 / (2.0 * args.sigma_m**2)

    def loss_fn(p, xb, key):
        xn = (xb - mean_j) / std_j
        mu, logvar = encode(p, xn)
        eps = jax.random.normal(key, mu.shape)
        z = mu + jnp.exp(0.5 * logvar) * eps
        y = decode(p, z) * std_j + mean_j
        sse = ((y - xb) ** 2).sum((1, 2)).mean()
        kl = (0.5 * (jnp.exp(logvar) + mu**2 - 1.0 - logvar).sum(1)).mean()
        return c1 * sse + args.beta * kl, (sse, kl)

    @jax.jit
    def step(p, s, xb, key):
        (l, aux), g = jax.value_and_grad(loss_fn, has_aux=True)(p, xb, key)
        u, s = opt.update(g, s, p)
        return optax.apply_updates(p, u), s, l, aux

    @jax.jit
    def recon_mean(p, xb):
        mu, _ = encode(p, (xb - mean_j) / std_j)
        return decode(p, mu) * std_j + mean_j

    def eval_mpjpe(p, a):
        out = np.concatenate([np.asarray(recon_mean(p, a[i : i + 4096])) for i in range(0, len(a), 4096)])
        return mpjpe_mm(out, a)

    log(f"{args.frame}: D={D} H={H} decoder {decoder_macs(D, H)} MACs, encoder {encoder_macs(D, H)} MACs; "
        f"{n} train windows, {xv.shape[0]} val; {steps_per_epoch} steps/epoch x {args.epochs} epochs")
    key = jax.random.PRNGKey(args.seed + 1)
    x_j = jnp.asarray(x)
    t0 = time.time()
    for epoch in range(epoch0, args.epochs):
        perm = np.random.default_rng([args.seed, epoch]).permutation(n)
        ls, ss, ks = 0.0, 0.0, 0.0
        for i in range(steps_per_epoch):
            idx = perm[i * args.batch : (i + 1) * args.batch]
            k = jax.random.fold_in(key, epoch * steps_per_epoch + i)
            params, ostate, l, (sse, kl) = step(params, ostate, x_j[idx], k)
            ls, ss, ks = ls + float(l), ss + float(sse), ks + float(kl)
        m = steps_per_epoch
        line = f"epoch {epoch + 1}/{args.epochs} loss {ls / m:.2f} sse {ss / m * 1e4:.2f}cm2 kl {ks / m:.2f}"
        last = epoch + 1 == args.epochs
        if (epoch + 1) % args.eval_every == 0 or last:
            line += f" | val MPJPE {eval_mpjpe(params, xv):.2f} mm train(5k) {eval_mpjpe(params, x[:: max(1, n // 5000)]):.2f} mm"
        log(line + f" [{time.time() - t0:.0f}s]")
        if (epoch + 1) % args.ckpt_every == 0 or last:
            with open(ckpt + ".tmp", "wb") as f:
                pickle.dump({"cfg": cfg, "epoch": epoch + 1,
                             "params": jax.tree_util.tree_map(np.asarray, params),
                             "opt": jax.tree_util.tree_map(np.asarray, ostate),
                             "mean": mean, "std": std, "command": command,
                             "train_seconds": secs0 + time.time() - t0}, f)
            os.replace(ckpt + ".tmp", ckpt)
    val = eval_mpjpe(params, xv)
    res = dict(cfg, val_mpjpe_mm=val, train_seconds=time.time() - t0,
               decoder_macs=decoder_macs(D, H), encoder_macs=encoder_macs(D, H))
    with open(os.path.join(args.run, "result.json"), "w") as f:
        json.dump(res, f, indent=1)
    log(f"done: val MPJPE {val:.2f} mm")


# ---------------------------------------------------------------- export
def sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        h.update(f.read())
    return h.hexdigest()


def g9(a):
    """Floats with 9 significant digits: round-trips f32 exactly, keeps the JSON small."""
    return [float(f"{v:.9g}") for v in np.asarray(a, np.float32).ravel()]


def export(args):
    import jax
    import jax.numpy as jnp
    import onnx
    import onnxruntime as ort
    from jax2onnx import to_onnx
    from safetensors.numpy import save_file

    jax.config.update("jax_default_matmul_precision", "highest")
    with open(os.path.join(args.run, "ckpt.pkl"), "rb") as f:
        st = pickle.load(f)
    cfg = st["cfg"]
    if cfg["frame"] != args.frame:
        sys.exit(f"{args.run}: trained on {cfg['frame']} windows, asked to export {args.frame}")
    if st["epoch"] != cfg["epochs"]:
        log(f"warning: exporting epoch {st['epoch']} of {cfg['epochs']} (unfinished run)")
    p = {k: np.ascontiguousarray(v, np.float32) for k, v in st["params"].items()}
    mean, std = st["mean"].astype(np.float32), st["std"].astype(np.float32)
    D, H = cfg["latent"], cfg["hidden"]
    index = json.load(open(os.path.join(cfg["windows"], "index.json")))
    os.makedirs(args.out, exist_ok=True)
    # safetensors, exactly the contract's names and metadata
    tensors = {"norm.mean": mean, "norm.std": std}
    tensors.update(p)
    meta = {"format": "egopose-seqvae-v2", "frame": args.frame, "T": str(T), "J": str(J),
            "latent": str(D), "hidden": str(H), "leaky_slope": str(SLOPE), "fps": "25",
            "seed": str(cfg["seed"]), "train_clips": str(index["clips_train"]),
            "git_recipe": RECIPE}
    st_path = os.path.join(args.out, f"{args.frame}_vae.safetensors")
    save_file(tensors, st_path, metadata=meta)

    pj = {k: jnp.asarray(v) for k, v in p.items()}
    mean_j, std_j = jnp.asarray(mean), jnp.asarray(std)

    def decoder(z):
        return decode(pj, z) * std_j + mean_j

    onnx_path = os.path.join(args.out, f"{args.frame}_decoder.onnx")
    model = to_onnx(decoder, [(1, D)], model_name=f"egopose_{args.frame}_decoder", opset=18,
                    input_names=["z"], output_names=["joints"])
    onnx.checker.check_model(model)
    onnx.save_model(model, onnx_path)
    m2 = onnx.load(onnx_path)
    ops = sorted({n.op_type for n in m2.graph.node})
    ins = [(i.name, [d.dim_value for d in i.type.tensor_type.shape.dim]) for i in m2.graph.input]
    outs = [(o.name, [d.dim_value for d in o.type.tensor_type.shape.dim]) for o in m2.graph.output]
    if ins != [("z", [1, D])] or outs != [("joints", [1, T, C])]:
        sys.exit(f"{onnx_path}: unexpected I/O {ins} -> {outs}")
    sess = ort.InferenceSession(onnx_path, providers=["CPUExecutionProvider"])

    # parity vectors: z = 0, the encoder means of two validation windows, two N(0, I) draws
    xv = load(cfg["windows"], "val", args.frame)
    pick = [0, len(xv) // 3, (2 * len(xv)) // 3]
    wins = xv[pick]
    mu, _ = encode(pj, (jnp.asarray(wins) - mean_j) / std_j)
    mu = np.asarray(mu, np.float32)
    rng = np.random.default_rng(12345)
    zs = np.concatenate([np.zeros((1, D), np.float32), mu[:2], rng.standard_normal((2, D)).astype(np.float32)])
    max_diff = 0.0
    dec_cases = []
    for z in zs:
        y_ort = sess.run(["joints"], {"z": z[None]})[0]
        y_jax = np.asarray(decoder(jnp.asarray(z[None])))
        max_diff = max(max_diff, float(np.abs(y_ort - y_jax).max()))
        dec_cases.append({"z": g9(z), "joints": g9(y_ort[0])})
    if max_diff > 1e-5:
        sys.exit(f"onnxruntime vs JAX decoder differ by {max_diff} m (> 1e-5)")
    tract_note = check_tract(onnx_path, zs, sess)
    enc_cases = [{"window": g9(w), "mu": g9(m)} for w, m in zip(wins, mu)]
    # whole-validation reconstruction (encoder mean -> decoder), as on the device
    out = []
    for i in range(0, len(xv), 4096):
        m_, _ = encode(pj, (jnp.asarray(xv[i : i + 4096]) - mean_j) / std_j)
        out.append(np.asarray(decoder(m_)))
    val_mm = mpjpe_mm(np.concatenate(out), xv)
    parity = {"frame": args.frame, "latent": D, "hidden": H, "T": T, "C": C,
              "layout": "joints/window: [T][C] row-major, metres; z, mu: [D]",
              "decoder_by": "onnxruntime " + ort.__version__ + f" (max |ort - jax| = {max_diff:.2e} m)",
              "encoder_by": "jax (mean only)", "decoder": dec_cases, "encoder": enc_cases}
    par_path = os.path.join(args.out, f"parity_{args.frame}.json")
    with open(par_path, "w") as f:
        json.dump(parity, f, separators=(",", ":"))
        f.write("\n")
    summary = {"frame": args.frame, "latent": D, "hidden": H, "seed": cfg["seed"],
               "epochs": st["epoch"], "val_mpjpe_mm": round(val_mm, 2),
               "decoder_macs": decoder_macs(D, H), "onnx_ops": ops,
               "ort_vs_jax_max_abs_m": max_diff, "tract": tract_note,
               "files": {pth: {"bytes": os.path.getsize(pth), "sha256": sha256(pth)}
                         for pth in [st_path, onnx_path, par_path]},
               "train_clips": index["clips_train"], "val_clips": index["clips_val"],
               "windows_train": index["windows_train"], "windows_val": index["windows_val"]}
    summary["train_command"] = st.get("command", "")
    summary["train_seconds"] = round(st.get("train_seconds", 0.0))
    summary["export_command"] = "python " + " ".join([RECIPE] + sys.argv[1:])
    summary["data_sources"] = sorted({c["source"] + ": " + c["licence"] for c in index["clips"]})
    summary["windows_seed"] = index["seed"]
    with open(os.path.join(args.run, "export.json"), "w") as f:
        json.dump(summary, f, indent=1)
    print(json.dumps(summary, indent=1))


def check_tract(onnx_path, zs, sess):
    """Load the decoder in tract (python bindings) and compare with onnxruntime."""
    try:
        import tract
    except ImportError:
        return "not checked (python package tract not installed)"
    m = tract.onnx().load(onnx_path).into_model().into_runnable()
    worst = 0.0
    for z in zs:
        y = m.run([z[None].astype(np.float32)])[0].to_numpy()
        worst = max(worst, float(np.abs(y - sess.run(["joints"], {"z": z[None]})[0]).max()))
    if worst > 1e-4:
        sys.exit(f"tract vs onnxruntime differ by {worst} m")
    return f"tract {tract.version()} (python) loads it; max |tract - ort| = {worst:.2e} m"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train")
    t.add_argument("--frame", choices=["local", "global"], required=True)
    t.add_argument("--windows", default="out/prior_windows")
    t.add_argument("--run", required=True)
    t.add_argument("--latent", type=int, default=16)
    t.add_argument("--hidden", type=int, default=32)
    t.add_argument("--epochs", type=int, default=60)
    t.add_argument("--batch", type=int, default=256)
    t.add_argument("--lr", type=float, default=2e-3)
    t.add_argument("--sigma-m", type=float, default=0.01)
    t.add_argument("--beta", type=float, default=1.0)
    t.add_argument("--seed", type=int, default=1)
    t.add_argument("--eval-every", type=int, default=5)
    t.add_argument("--ckpt-every", type=int, default=5)
    e = sub.add_parser("export")
    e.add_argument("--frame", choices=["local", "global"], required=True)
    e.add_argument("--run", required=True)
    e.add_argument("--out", default="models/prior")
    a = ap.parse_args()
    train(a) if a.cmd == "train" else export(a)


if __name__ == "__main__":
    main()
