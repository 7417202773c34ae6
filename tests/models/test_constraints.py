"""The point-count constraint: exactly K trajectory points, then `]"` and EOS, model logits otherwise kept."""

import pytest

from samllm.models.constraints import PointCount
from samllm.prompts import parse_answer

torch = pytest.importorskip("torch")

HEAD = (
    "Thought:\n- Notable features: Ahead is free\n- Potential behavior: Normal Keep lane\nFinal Answer:\n"
    '- Intention: "0: Keep lane"\n- Trajectory: "['
)


def points(n: int) -> str:
    return ", ".join(f"({3.0 * (i + 1):.2f},{0.01 * i:.2f})" for i in range(n))


@pytest.fixture(scope="module")
def tok():
    from samllm.models.tiny import build_tokenizer

    return build_tokenizer()


def decode_with(
    tok, constraint, reference: str, fallback: str = ")", width: int = 3, max_steps: int = 400
) -> str:
    """Greedy decoding by a scripted "model" that wants the tokens of `reference` (score 10) and likes
    `fallback` second (score 5); the constraint's processor edits its scores at every step."""
    want = tok(reference, add_special_tokens=False).input_ids
    second = tok(fallback, add_special_tokens=False).input_ids[0]
    ids = [tok.eos_token_id] * width  # a left-padded "prompt"
    proc = constraint.processor(width)
    for step in range(max_steps):
        scores = torch.zeros((1, len(tok)))
        scores[0, second] = 5.0
        if step < len(want):
            scores[0, want[step]] = 10.0
        else:
            scores[0, tok.eos_token_id] = 10.0
        nxt = int(proc(torch.tensor([ids]), scores)[0].argmax())
        if nxt == tok.eos_token_id:
            break
        ids.append(nxt)
    return tok.decode(ids[width:], skip_special_tokens=True)


def test_an_answer_running_past_k_points_is_closed_at_k(tok):
    text = decode_with(tok, PointCount(tok, 4), HEAD + points(25) + ']"')
    assert text == HEAD + points(4) + ']"'
    p = parse_answer(text, "lc4")
    assert p.ok, p.reason
    assert p.points[-1] == pytest.approx((12.0, 0.03))


def test_an_answer_closing_early_is_kept_open_until_k(tok):
    # the model wants to close after 2 points; closing is forbidden, so it writes its second choice
    text = decode_with(tok, PointCount(tok, 4), HEAD + points(2) + ']"', fallback="), (")
    tail = text[len(HEAD) :]
    assert tail.startswith(points(2)) and "]" not in tail[: len(points(2)) + 2]


def test_a_correct_answer_is_untouched_and_ends_with_eos(tok):
    ref = HEAD + points(20) + ']"'
    assert decode_with(tok, PointCount(tok, 20), ref) == ref
    assert decode_with(tok, PointCount(tok, 4), HEAD[:40]) == HEAD[:40]  # no trajectory line: free


def test_actions(tok):
    c = PointCount(tok, 2)
    assert c.action("Thought:")[0] == "free"
    kind, banned = c.action(HEAD + "(1.00,2.00), (3.00,4.0")
    assert kind == "ban" and c._first_token(')]"') not in set(banned.tolist())
    assert c.action(HEAD + "(1.00,2.00), (3.00,4.00)") == ("force", c._first_token(']"'))
    assert c.action(HEAD + '(1.00,2.00), (3.00,4.00)]"') == ("force", tok.eos_token_id)
    assert c.action(HEAD + "(1.00,2.00)]")[0] == "free"  # closed early by the model: left to the parser
