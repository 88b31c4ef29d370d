//! One forward and one backward pass of `L = sum of the output` on a fresh tape.

use ndarray::s;
use ovi_nn::checkpoint::NamedTensor;
use ovi_tape::{Mat, Tape, Var};

use super::check::{Job, Model};

/// What `ovi grads` writes: the forward value first, then `grad.<parameter>` in file
/// order, then `grad.<input>` in the module's input order.
#[derive(Debug)]
pub(crate) struct Output {
    /// The tensors, in PyTorch shapes.
    pub tensors: Vec<NamedTensor>,
}

/// Runs the module on the checked inputs and differentiates the sum of its output.
pub(crate) fn run(job: &Job) -> Output {
    let mut t = Tape::new();
    let p = job.store.bind(&mut t);
    // The tape nodes of every input, in spec order; the agent's `inputs` is one node per
    // time step.
    let mut leaves: Vec<Vec<Var>> = Vec::new();
    let leaf = |t: &mut Tape, name: &str, m: Mat| {
        let differentiated = job.specs.iter().any(|s| s.name == name && s.differentiated);
        let v = if differentiated {
            t.variable(m)
        } else {
            t.constant(m)
        };
        t.name(v, name.to_string())
    };
    let (y, shape) = match &job.model {
        Model::Qmix(m) => {
            let qs = leaf(&mut t, "agent_qs", job.input("agent_qs").to_mat());
            let states = leaf(&mut t, "states", job.input("states").to_mat());
            leaves.extend([vec![qs], vec![states]]);
            let y = m.forward(&mut t, &p, qs, states);
            (y, vec![t.shape(y).0, 1])
        }
        Model::Qplex(m) => {
            let names = ["agent_qs", "states", "actions", "max_q_i"];
            let v: Vec<Var> = names
                .iter()
                .map(|&n| leaf(&mut t, n, job.input(n).to_mat()))
                .collect();
            leaves.extend(v.iter().map(|&x| vec![x]));
            let y = m.forward(&mut t, &p, v[0], v[1], v[2], v[3]);
            (y, vec![t.shape(y).0, 1])
        }
        Model::Agent(a) => {
            let x = job.input("inputs");
            let (steps, batch) = (x.shape[0], x.shape[1]);
            let all = x.to_mat(); // (T·B) × in: step k is rows k·B .. (k+1)·B
            let xs: Vec<Var> = (0..steps)
                .map(|k| {
                    let rows = all.slice(s![k * batch..(k + 1) * batch, ..]).to_owned();
                    leaf(&mut t, "inputs", rows)
                })
                .collect();
            let mut h = leaf(&mut t, "hidden", job.input("hidden").to_mat());
            leaves.extend([xs.clone(), vec![h]]);
            let mut qs = Vec::with_capacity(steps);
            for &xk in &xs {
                let (q, h2) = a.forward(&mut t, &p, xk, h);
                qs.push(q);
                h = h2;
            }
            let y = t.concat_rows(&qs);
            (y, vec![steps, batch, a.n_actions()])
        }
    };
    let y = t.name(y, job.module.output_name());
    let loss = t.sum(y);
    t.backward(loss);

    let mut tensors = vec![NamedTensor::from_mat(
        job.module.output_name(),
        &shape,
        t.value(y),
    )];
    let grads = job.store.grads(&t, &p);
    for (id, param) in job.store.iter() {
        tensors.push(NamedTensor::from_mat(
            format!("grad.{}", param.name),
            &param.shape,
            grads.get(id),
        ));
    }
    for (spec, vars) in job.specs.iter().zip(&leaves) {
        if !spec.differentiated {
            continue;
        }
        let data = vars
            .iter()
            .flat_map(|&v| match t.grad(v) {
                Some(g) => g.iter().copied().collect::<Vec<_>>(),
                None => vec![0.0; t.value(v).len()],
            })
            .collect();
        let shape = job.input(spec.name).shape.clone();
        tensors.push(NamedTensor::new(format!("grad.{}", spec.name), shape, data));
    }
    Output { tensors }
}
