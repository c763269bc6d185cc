//! Graph algorithms over viewpoint indices, written once for the mapper, its evaluation, the guide
//! and the world generator: breadth-first paths and hop counts, Dijkstra's shortest path, connected
//! components and Kruskal's joining of a forest's pieces.
//!
//! A graph is given as adjacency lists (`adj[u]` the nodes one edge from `u`, in the order a search
//! tries them; [`adjacency`] builds them from an edge test) or, for weighted paths, as an edge
//! list. Dijkstra's search, the component search and the union-find are petgraph's; the
//! breadth-first search is written here because its tie rule (below) is not petgraph's.

use petgraph::graph::{DiGraph, NodeIndex, UnGraph};
use petgraph::visit::{Dfs, VisitMap};

/// Adjacency lists over nodes `0..n`: `adj[i]` holds every `j` (ascending) with `edge(i, j)`.
pub fn adjacency(n: usize, edge: impl Fn(usize, usize) -> bool) -> Vec<Vec<usize>> {
    (0..n)
        .map(|i| (0..n).filter(|&j| edge(i, j)).collect())
        .collect()
}

/// Breadth-first search from `from`: each reached node's parent (the start is its own) and hop
/// count. Stops once `until` is taken from the queue.
fn breadth_first(
    adj: &[Vec<usize>],
    from: usize,
    until: Option<usize>,
) -> Vec<Option<(usize, usize)>> {
    let mut reached = vec![None; adj.len()];
    reached[from] = Some((from, 0));
    let mut queue = std::collections::VecDeque::from([from]);
    while let Some(u) = queue.pop_front() {
        if Some(u) == until {
            break;
        }
        let hops = reached[u].map_or(0, |(_, h)| h) + 1;
        for &v in &adj[u] {
            if reached[v].is_none() {
                reached[v] = Some((u, hops));
                queue.push_back(v);
            }
        }
    }
    reached
}

/// A path of fewest edges from `from` to `to` (`[from]` when they are the same node); `None` when
/// `to` cannot be reached.
///
/// Ties: the path is the breadth-first tree's. Nodes leave the queue in the order they were
/// reached, each tries its neighbours in list order, and a node's parent is the first node to reach
/// it. So among equally short paths the one through neighbours listed earlier wins, node by node
/// from the start (`0 -> {1, 2} -> 3` goes through 1 when `adj[0] = [1, 2]`).
pub fn bfs_path(adj: &[Vec<usize>], from: usize, to: usize) -> Option<Vec<usize>> {
    let reached = breadth_first(adj, from, Some(to));
    reached[to]?;
    let mut path = vec![to];
    while let Some(&u) = path.last().filter(|&&u| u != from) {
        path.push(reached[u].expect("a reached node has a parent").0);
    }
    path.reverse();
    Some(path)
}

/// The number of edges on a shortest path from `from` to every node (`None` where unreachable).
pub fn hops(adj: &[Vec<usize>], from: usize) -> Vec<Option<usize>> {
    breadth_first(adj, from, None)
        .into_iter()
        .map(|r| r.map(|(_, h)| h))
        .collect()
}

/// A path of least total weight from `from` to `to` over the undirected `edges` `(a, b, weight)`
/// of a graph of `n` nodes (weights non-negative), by Dijkstra's algorithm (petgraph's A* with a
/// zero estimate); `None` when `to` cannot be reached.
///
/// Ties follow petgraph's search and depend on the order of `edges`, the same on every run: a node
/// tries its edges latest-added first (those where it is the first end, then those where it is the
/// second), and among queued nodes of equal distance the binary heap decides. On the square
/// `0-1, 0-2, 1-3, 2-3` (unit weights, in that order) the path from 0 to 3 is `0, 2, 3`, where
/// [`bfs_path`] over ascending lists gives `0, 1, 3`.
pub fn dijkstra_path(
    n: usize,
    edges: impl IntoIterator<Item = (usize, usize, f64)>,
    from: usize,
    to: usize,
) -> Option<Vec<usize>> {
    let mut g: UnGraph<(), f64> = UnGraph::with_capacity(n, 0);
    let nodes: Vec<NodeIndex> = (0..n).map(|_| g.add_node(())).collect();
    for (a, b, w) in edges {
        g.add_edge(nodes[a], nodes[b], w);
    }
    petgraph::algo::astar(
        &g,
        nodes[from],
        |v| v == nodes[to],
        |e| *e.weight(),
        |_| 0.0,
    )
    .map(|(_, path)| path.into_iter().map(|v| v.index()).collect())
}

/// A component label per node, numbered 0, 1, ... in the order of each component's first node.
///
/// With symmetric lists these are the connected components. Otherwise (edges one way only) a label
/// holds what its first node reaches through nodes not yet labelled: `[[], [0]]` labels `[0, 1]`.
pub fn components(adj: &[Vec<usize>]) -> Vec<usize> {
    let mut g: DiGraph<(), ()> = DiGraph::with_capacity(adj.len(), 0);
    let nodes: Vec<NodeIndex> = (0..adj.len()).map(|_| g.add_node(())).collect();
    for (u, list) in adj.iter().enumerate() {
        for &v in list {
            g.add_edge(nodes[u], nodes[v], ());
        }
    }
    let mut labels = vec![0; adj.len()];
    let mut dfs = Dfs::empty(&g);
    let mut next = 0;
    for &s in &nodes {
        if dfs.discovered.is_visited(&s) {
            continue;
        }
        dfs.move_to(s);
        while let Some(v) = dfs.next(&g) {
            labels[v.index()] = next;
        }
        next += 1;
    }
    labels
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The square 0-1, 0-2, 1-3, 2-3 with a tail 3-4, and 5 alone.
    fn square() -> Vec<Vec<usize>> {
        let edges = [(0, 1), (0, 2), (1, 3), (2, 3), (3, 4)];
        adjacency(6, |i, j| edges.contains(&(i, j)) || edges.contains(&(j, i)))
    }

    #[test]
    fn adjacency_lists_ascend() {
        assert_eq!(
            square(),
            [
                vec![1, 2],
                vec![0, 3],
                vec![0, 3],
                vec![1, 2, 4],
                vec![3],
                vec![]
            ]
        );
    }

    #[test]
    fn breadth_first_paths_break_ties_by_list_order() {
        let adj = square();
        // 0 reaches 1 and 2 (in that order); 1 leaves the queue first and reaches 3, then 4.
        assert_eq!(bfs_path(&adj, 0, 3), Some(vec![0, 1, 3]));
        assert_eq!(bfs_path(&adj, 0, 4), Some(vec![0, 1, 3, 4]));
        // Listing 2 before 1 at node 0 sends the path through 2.
        let mut swapped = adj.clone();
        swapped[0] = vec![2, 1];
        assert_eq!(bfs_path(&swapped, 0, 3), Some(vec![0, 2, 3]));
        assert_eq!(bfs_path(&adj, 4, 0), Some(vec![4, 3, 1, 0]));
        assert_eq!(bfs_path(&adj, 2, 2), Some(vec![2]));
        assert_eq!(bfs_path(&adj, 0, 5), None);
        // 0 - 1 - 2 - 3 with a shortcut 0 - 2.
        let chord = vec![vec![1, 2], vec![0, 2], vec![1, 0, 3], vec![2]];
        assert_eq!(bfs_path(&chord, 0, 3), Some(vec![0, 2, 3]));
    }

    #[test]
    fn hop_counts() {
        assert_eq!(
            hops(&square(), 0),
            [Some(0), Some(1), Some(1), Some(2), Some(3), None]
        );
        assert_eq!(hops(&square(), 5), [None, None, None, None, None, Some(0)]);
    }

    #[test]
    fn dijkstra_by_hand() {
        let unit = [(0, 1, 1.0), (0, 2, 1.0), (1, 3, 1.0), (2, 3, 1.0)];
        // Node 0 tries 0-2 (added after 0-1) first; both 1 and 2 are queued at distance 1 and the
        // heap gives 2 first, which queues 3 at distance 2 with parent 2; from 1, 3 is no shorter.
        assert_eq!(dijkstra_path(4, unit, 0, 3), Some(vec![0, 2, 3]));
        // Weights: 0-1-3 costs 1 + 1, 0-2-3 costs 1 + 5.
        let weighted = [(0, 1, 1.0), (0, 2, 1.0), (1, 3, 1.0), (2, 3, 5.0)];
        assert_eq!(dijkstra_path(4, weighted, 0, 3), Some(vec![0, 1, 3]));
        // Fewer edges do not win against less weight: 0-3 weighs 4, 0-1-2-3 weighs 3.
        let long = [(0, 3, 4.0), (0, 1, 1.0), (1, 2, 1.0), (2, 3, 1.0)];
        assert_eq!(dijkstra_path(4, long, 0, 3), Some(vec![0, 1, 2, 3]));
        assert_eq!(dijkstra_path(5, unit, 0, 4), None);
    }

    #[test]
    fn components_are_numbered_by_first_node() {
        // Pieces {0, 3}, {1, 4} and {2}: labelled in the order of 0, 1, 2.
        let adj = vec![vec![3], vec![4], vec![], vec![0], vec![1]];
        assert_eq!(components(&adj), [0, 1, 2, 0, 1]);
        assert_eq!(components(&square()), [0, 0, 0, 0, 0, 1]);
        // An edge one way only: 0 reaches nothing, 1 reaches 0 (already labelled).
        assert_eq!(components(&[vec![], vec![0]]), [0, 1]);
        assert_eq!(components(&[vec![1], vec![]]), [0, 0]);
        assert!(components(&[]).is_empty());
    }
}
