"""Brute-force references for the learning core, written independently of the package.

Plain Python loops over hypotheses, queries and answers, with ``math.exp`` / ``math.log``;
nothing here calls a ``richpref`` function. Vectors are lists of floats (``array.tolist()``).
A model is described by the plain attributes of an ``ObservationModel`` (query, beta_c,
beta_f, feature_score, epsilon), read as numbers and strings.

Answers are keyed ``(choice, feature)`` with choice 0 (A) or 1 (B) and feature an index, or
``-1`` for "no feature" (a comparison-only answer, or a skip when the model has an epsilon).
"""

from __future__ import annotations

import math

# Oracle ties: values closer than this are treated as equal (the package uses a tighter
# tolerance; the test problems keep non-tied values far apart, and exact ties at 0).
TIE = 1e-9
SKIP = -1


def dot(a, b):
    return sum(x * y for x, y in zip(a, b, strict=True))


def sigmoid(x):
    if x >= 0:
        return 1.0 / (1.0 + math.exp(-x))
    e = math.exp(x)
    return e / (1.0 + e)


def log_sigmoid(x):
    if x >= 0:
        return -math.log1p(math.exp(-x))
    return x - math.log1p(math.exp(x))


def choice_probs(theta, dphi, beta):
    """Eq. 3: [P(A), P(B)]; beta = inf gives the indicator with ties split evenly."""
    z = dot(theta, dphi)
    if math.isinf(beta):
        if z > TIE:
            return [1.0, 0.0]
        if z < -TIE:
            return [0.0, 1.0]
        return [0.5, 0.5]
    return [sigmoid(beta * z), sigmoid(-beta * z)]


def choice_log_probs(theta, dphi, beta):
    """Log of eq. 3, computed stably (finite beta only)."""
    z = dot(theta, dphi)
    return [log_sigmoid(beta * z), log_sigmoid(-beta * z)]


def feature_scores(theta, dphi, kind, choice):
    """The g_i of eq. 4 for one choice."""
    if kind == "magnitude":
        return [abs(t * x) for t, x in zip(theta, dphi, strict=True)]
    if kind == "paper":
        return [t * abs(x) for t, x in zip(theta, dphi, strict=True)]
    if kind == "signed":
        sign = 1.0 if choice == 0 else -1.0
        return [sign * t * x for t, x in zip(theta, dphi, strict=True)]
    raise AssertionError(kind)


def softmax(scores, beta):
    """Eq. 4's softmax; beta = inf is uniform over the maximisers."""
    if math.isinf(beta):
        top = max(scores)
        tied = [s >= top - TIE for s in scores]
        count = sum(tied)
        return [1.0 / count if t else 0.0 for t in tied]
    logits = [beta * s for s in scores]
    top = max(logits)
    weights = [math.exp(v - top) for v in logits]
    total = sum(weights)
    return [w / total for w in weights]


def log_softmax(scores, beta):
    logits = [beta * s for s in scores]
    top = max(logits)
    log_total = top + math.log(sum(math.exp(v - top) for v in logits))
    return [v - log_total for v in logits]


def feature_probs(model, theta, dphi, choice):
    """P(f | theta, q[, c]) under the model's score."""
    return softmax(feature_scores(theta, dphi, model.feature_score, choice), model.beta_f)


def skips(model, theta, dphi, choice):
    """Eq. 8: True when every P(f | theta, q) is within epsilon of 1/d."""
    probs = feature_probs(model, theta, dphi, choice)
    d = len(probs)
    return all(abs(p - 1.0 / d) <= model.epsilon for p in probs)


def answer_probs(model, theta, dphi):
    """The model's answer distribution, skips not modelled: {(c, f): P(c, f | theta, q)}."""
    pc = choice_probs(theta, dphi, model.beta_c)
    out = {}
    for c in (0, 1):
        if model.query == "comparison":
            out[(c, SKIP)] = pc[c]
        else:
            pf = feature_probs(model, theta, dphi, c)
            for f, p in enumerate(pf):
                out[(c, f)] = pc[c] * p
    return out


def answer_probs_with_skip(model, theta, dphi):
    """Skips as answers of their own: P(c, f)(1 - S_c) and P(c, skip) = P(c) S_c."""
    pc = choice_probs(theta, dphi, model.beta_c)
    out = {}
    for c in (0, 1):
        s = 1.0 if skips(model, theta, dphi, c) else 0.0
        pf = feature_probs(model, theta, dphi, c)
        for f, p in enumerate(pf):
            out[(c, f)] = pc[c] * p * (1.0 - s)
        out[(c, SKIP)] = pc[c] * s
    return out


def answer_likelihood(model, theta, dphi, choice, feature):
    """The belief-update factor of one answer: P(c) P(f|c), or P(c) alone for no feature."""
    p = choice_probs(theta, dphi, model.beta_c)[choice]
    if feature != SKIP:
        p *= feature_probs(model, theta, dphi, choice)[feature]
    return p


def skip_evidence_likelihood(model, theta, dphi, choice, feature):
    """The update factor with the skip as evidence: :func:`answer_likelihood` times eq. 8's
    P(skip | theta, q, c) for an "I don't know", times 1 - P(skip) for a named feature."""
    lapse = model.skip_lapse
    s = (1.0 - lapse) if skips(model, theta, dphi, choice) else lapse
    return answer_likelihood(model, theta, dphi, choice, feature) * (
        s if feature == SKIP else 1.0 - s
    )


def answer_log_likelihood(model, theta, dphi, choice, feature):
    """Log of :func:`answer_likelihood` for finite betas, computed in log space."""
    out = choice_log_probs(theta, dphi, model.beta_c)[choice]
    if feature != SKIP:
        scores = feature_scores(theta, dphi, model.feature_score, choice)
        out += log_softmax(scores, model.beta_f)[feature]
    return out


def posterior(model, hypotheses, prior, answers):
    """Eq. 2 applied answer by answer: a list of probabilities (answers: (dphi, c, f))."""
    weights = list(prior)
    for dphi, c, f in answers:
        weights = [
            w * answer_likelihood(model, theta, dphi, c, f)
            for w, theta in zip(weights, hypotheses, strict=True)
        ]
        total = sum(weights)
        weights = [w / total for w in weights]
    return weights


def log_posterior(model, hypotheses, prior, answers):
    """Eq. 2 in log space (finite betas): log b(theta) + sum_t log P(a_t | theta), normalised."""
    logs = [math.log(p) for p in prior]
    for dphi, c, f in answers:
        logs = [
            v + answer_log_likelihood(model, theta, dphi, c, f)
            for v, theta in zip(logs, hypotheses, strict=True)
        ]
    top = max(logs)
    log_total = top + math.log(sum(math.exp(v - top) for v in logs))
    return [v - log_total for v in logs]


def volume_removal(model, hypotheses, belief, dphi):
    """Eq. 7 with eq. 6, literally: E_theta sum_a P(a|theta,q) V(q,a), V = E_theta'[1 - P]."""
    tables = [answer_probs(model, theta, dphi) for theta in hypotheses]
    answers = list(tables[0])
    volume = {}
    for a in answers:
        volume[a] = sum(b2 * (1.0 - t2[a]) for b2, t2 in zip(belief, tables, strict=True))
    total = 0.0
    for b, table in zip(belief, tables, strict=True):
        total += b * sum(table[a] * volume[a] for a in answers)
    return total


def skip_volume_removal(model, hypotheses, belief, dphi):
    """Eq. 10 as printed (with eq. 8 and eq. 9).

    E_theta[ P(skip) sum_c P(c) V^skip(q, c) + (1 - P(skip)) sum_a P(a) V(q, a) ] with
    V^skip(q, c) = E_theta'[1 - P(c | theta')] and V(q, a) = E_theta'[1 - P(a | theta')].
    For the "signed" score, P(skip) depends on the choice and moves inside the sum over c.
    """
    choice = [choice_probs(theta, dphi, model.beta_c) for theta in hypotheses]
    rich = [answer_probs(model, theta, dphi) for theta in hypotheses]
    skip = [[skips(model, theta, dphi, c) for c in (0, 1)] for theta in hypotheses]
    answers = list(rich[0])
    v_skip = [
        sum(b2 * (1.0 - pc2[c]) for b2, pc2 in zip(belief, choice, strict=True)) for c in (0, 1)
    ]
    v = {a: sum(b2 * (1.0 - r2[a]) for b2, r2 in zip(belief, rich, strict=True)) for a in answers}
    total = 0.0
    for i, b in enumerate(belief):
        if model.feature_score == "signed":
            inner = 0.0
            for c in (0, 1):
                s = 1.0 if skip[i][c] else 0.0
                answered = sum(rich[i][a] * v[a] for a in answers if a[0] == c)
                inner += s * choice[i][c] * v_skip[c] + (1.0 - s) * answered
        else:
            assert skip[i][0] == skip[i][1]
            s = 1.0 if skip[i][0] else 0.0
            inner = s * sum(choice[i][c] * v_skip[c] for c in (0, 1)) + (1.0 - s) * sum(
                rich[i][a] * v[a] for a in answers
            )
        total += b * inner
    return total


def entropy(probs):
    return -sum(p * math.log(p) for p in probs if p > 0)


def information_gain(model, hypotheses, belief, dphi):
    """H(answer) - E_theta H(answer | theta); skips are answers of their own with an epsilon."""
    if model.query == "rich" and model.epsilon is not None:
        tables = [answer_probs_with_skip(model, theta, dphi) for theta in hypotheses]
    else:
        tables = [answer_probs(model, theta, dphi) for theta in hypotheses]
    answers = list(tables[0])
    marginal = [sum(b * t[a] for b, t in zip(belief, tables, strict=True)) for a in answers]
    conditional = sum(
        b * entropy([t[a] for a in answers]) for b, t in zip(belief, tables, strict=True)
    )
    return entropy(marginal) - conditional


def answer_noise(model, hypotheses, belief, dphi):
    """The noise part of eq. 7: E_theta[1 - sum_a P(a | theta, q)^2], skips ignored."""
    total = 0.0
    for b, theta in zip(belief, hypotheses, strict=True):
        table = answer_probs(model, theta, dphi)
        total += b * (1.0 - sum(p * p for p in table.values()))
    return total


def disagreement(model, hypotheses, belief, dphi):
    """The disagreement part of eq. 7: sum_a Var_theta P(a | theta, q), as a variance."""
    tables = [answer_probs(model, theta, dphi) for theta in hypotheses]
    total = 0.0
    for a in tables[0]:
        mean = sum(b * t[a] for b, t in zip(belief, tables, strict=True))
        total += sum(b * (t[a] - mean) ** 2 for b, t in zip(belief, tables, strict=True))
    return total


def mean_answer_probs(model, hypotheses, belief, dphi):
    """p̄_a = E_b P(a | theta, q), as a list over the answers."""
    tables = [answer_probs(model, theta, dphi) for theta in hypotheses]
    return [sum(b * t[a] for b, t in zip(belief, tables, strict=True)) for a in tables[0]]


def argmax_first(values):
    best = 0
    for i, v in enumerate(values):
        if v > values[best]:
            best = i
    return best


def measures(belief, hypotheses, truth_index, test_features=None):
    """The paper's four measures by loops; test_features[h][e] is a feature vector."""
    truth = hypotheses[truth_index]
    out = {
        "p_truth": belief[truth_index],
        "close_mass": sum(
            b for b, theta in zip(belief, hypotheses, strict=True) if dot(theta, truth) > 0.9
        ),
    }
    hat = argmax_first(belief)
    out["map_alignment"] = dot(hypotheses[hat], truth)
    if test_features is not None:
        losses = []
        for phi_truth, phi_hat in zip(test_features[truth_index], test_features[hat], strict=True):
            losses.append(
                max(0.0, dot(truth, [a - b for a, b in zip(phi_truth, phi_hat, strict=True)]))
            )
        out["regret"] = sum(losses) / len(losses)
    return out


def beta_c_curve(delta_phi, choices, reference, grid):
    """Eq. 11's objective: sum_i log 1 / (1 + exp(-I_i beta theta* . Phi_i))."""
    curve = []
    for beta in grid:
        total = 0.0
        for dphi, c in zip(delta_phi, choices, strict=True):
            sign = 1.0 if c == 0 else -1.0
            total += log_sigmoid(sign * beta * dot(reference, dphi))
        curve.append(total)
    return curve


def beta_f_curve(delta_phi, choices, features, reference, beta_c, grid, kind="magnitude"):
    """Eq. 12's objective: comparison term at beta_c plus the feature log-softmax at beta_f.

    Answers without a feature contribute the comparison term only. With beta_c = inf the
    comparison term is log of the oracle indicator (0 for consistent answers, log 1/2 at ties).
    """
    curve = []
    for beta_f in grid:
        total = 0.0
        for dphi, c, f in zip(delta_phi, choices, features, strict=True):
            if math.isinf(beta_c):
                total += math.log(choice_probs(reference, dphi, beta_c)[c])
            else:
                sign = 1.0 if c == 0 else -1.0
                total += log_sigmoid(sign * beta_c * dot(reference, dphi))
            if f != SKIP:
                scores = feature_scores(reference, dphi, kind, c)
                logits = [beta_f * s for s in scores]
                top = max(logits)
                total += logits[f] - top - math.log(sum(math.exp(v - top) for v in logits))
        curve.append(total)
    return curve
